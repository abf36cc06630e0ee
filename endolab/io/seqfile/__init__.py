"""Interchange formats: PLUS sequence files (``.seq.mha``, ``.seq.nrrd`` ...) and NDI-style CSV.

* :func:`read_plus_sequence` / :func:`write_plus_sequence` (:mod:`.plus`, :mod:`.write`): PLUS's
  MetaIO and NRRD sequence files, with images (grey or RGB, raw or compressed, attached or in a
  data file), every ``<From>To<To>Transform`` and its status, timestamps and the image orientation
  (:mod:`.header`, :mod:`.pixels`). PLUS's
  ``ProbeToReferenceTransform`` is endolab's ``T_reference_probe``.
* :func:`read_seq_mha` / :func:`write_seq_mha`: the same files seen as endolab tools tracked in the
  tracker frame -- ``scope`` is ``ScopeToTrackerTransform``, read back lower-cased, poses NaN unless
  OK, frames whose image is not OK dropped (what ``export_session_seq_mha`` writes).
* :func:`read_ndi_csv` / :func:`write_ndi_csv` (:mod:`.ndi_csv`): one row per tracker poll.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .ndi_csv import read_ndi_csv, write_ndi_csv
from .plus import PLUS_STATUSES, SUFFIXES, PlusSequence, read_plus_sequence, split_transform_name
from .write import write_plus_sequence

__all__ = [
    "PLUS_STATUSES",
    "SUFFIXES",
    "PlusSequence",
    "read_plus_sequence",
    "write_plus_sequence",
    "split_transform_name",
    "SeqMha",
    "write_seq_mha",
    "read_seq_mha",
    "write_ndi_csv",
    "read_ndi_csv",
]


@dataclass(frozen=True)
class SeqMha:
    """A sequence file's tools tracked in the tracker frame (:func:`read_seq_mha`).

    Attributes
    ----------
    t_s : numpy.ndarray, shape (N,)
        ``Timestamp`` of each frame (s).
    transforms : dict of str -> numpy.ndarray, shape (N, 4, 4)
        ``T_tracker_<tool>`` by tool name (``ScopeToTracker`` -> ``scope``, mm); NaN where not OK.
    frame_numbers : numpy.ndarray of int64, shape (N,)
        ``FrameNumber`` fields (-1 where absent).
    images : numpy.ndarray, shape (N, H, W, 3) uint8, or None
        Video frames in OpenCV's BGR order; None for tracking-only files.
    header : dict
        The global header fields.
    """

    t_s: np.ndarray
    transforms: dict
    frame_numbers: np.ndarray
    images: np.ndarray | None
    header: dict


def _plus_name(tool: str) -> str:
    return tool[:1].upper() + tool[1:] + "ToTracker"


def write_seq_mha(path, t_s, transforms: dict, *, frame_numbers=None, images=None, compress: bool = False):
    """Write endolab tools' ``T_tracker_<tool>`` (N, 4, 4) as a PLUS file (:func:`write_plus_sequence`).

    Tool ``scope`` is written as ``ScopeToTrackerTransform``; rows with NaN as identity with status
    INVALID; ``images`` (N, H, W, 3) BGR uint8 as RGB.
    """
    t = np.asarray(t_s, float).reshape(-1)
    return write_plus_sequence(
        path,
        t_s=t,
        transforms={_plus_name(k): v for k, v in transforms.items()},
        frame_numbers=frame_numbers,
        images=images,
        compress=compress,
    )


def read_seq_mha(path) -> SeqMha:
    """The ``<Tool>ToTracker`` transforms of a PLUS sequence file, as endolab tools (see :class:`SeqMha`).

    Raises
    ------
    DataError, InputError
        As :func:`read_plus_sequence`.
    """
    seq = read_plus_sequence(path)
    keep = seq.image_ok if seq.images is not None else np.ones(len(seq), bool)
    tools = {}
    for name in seq.transforms:
        tool, frame = split_transform_name(name)
        if frame == "Tracker":
            tools[tool[:1].lower() + tool[1:]] = seq.pose(name)[keep]
    images = None
    if seq.images is not None:
        images = np.stack([seq.bgr(i) for i in np.flatnonzero(keep)]) if keep.any() else None
    return SeqMha(seq.t_s[keep], tools, seq.frame_numbers[keep], images, seq.header)
