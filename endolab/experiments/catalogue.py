"""The experiments' named studies and recorded datasets: what ``endolab study`` and
``endolab record-dataset`` find by name.

Entries are ``"module:function"`` strings, imported only when used (listing costs nothing);
``tests/test_architecture.py`` resolves every one of them.
"""

from __future__ import annotations

from typing import NamedTuple

from ..studies.registry import Catalogue

__all__ = ["STUDIES", "DATASETS", "Dataset", "get_study"]

#: The built-in Monte-Carlo studies (``endolab study list``).
STUDIES = Catalogue(
    {
        "paper001-board-motion": (
            "endolab.experiments.board_motion.study:board_motion_study",
            "paper 001: Eq. 11 error of AX=XB, AX=YB, AX=BYC in the three layouts (Fig. 6a), 30 trials",
        ),
        "paper001-poses": (
            "endolab.experiments.board_motion.study:board_motion_poses_study",
            "paper 001: error and its Cramer-Rao bound against the number of calibration poses (nested "
            "subsets)",
        ),
        "paper001-distance": (
            "endolab.experiments.board_motion.study:board_distance_study",
            "paper 001 (beyond the paper): error and its Cramer-Rao bound against the board's distance",
        ),
        "paper000-angles": (
            "endolab.experiments.oblique.study:oblique_angle_study",
            "paper 000: Experiment 3's RMS re-projection error against the head angle, over calibrations",
        ),
        "paper002-tolerance": (
            "endolab.experiments.progressive.study:progressive_tolerance_study",
            "paper 002: minimum errors and frames to tolerance of the progressive schemes, over seeds",
        ),
        "paper002-error-sources": (
            "endolab.experiments.progressive.study:error_source_study",
            "paper 002: the forward-error floor with the unmodelled error sources, alone and combined",
        ),
        "handeye-design": (
            "endolab.experiments.design:design_study",
            "hand-eye design: tip error and its bound against poses, rotation spread, distance, outliers",
        ),
        "pivot-demo": (
            "endolab.studies.examples:pivot_study",
            "a cheap solver (pivot calibration) over noise levels: for trying out clusters",
        ),
    }
)


class Dataset(NamedTuple):
    """A paper's recorded dataset: how to record it and where it is shipped."""

    params: str  #: ``"module:function"`` of ``dataset_params(seed=None) -> Params`` (the recording's)
    recorder: str  #: ``"module:function"`` of ``record_dataset(params, path, *, progress) -> dict``
    folder: str  #: the shipped session folder in ``data/``
    description: str


#: The papers' recorded datasets (``endolab record-dataset PAPER``).
DATASETS = {
    "000": Dataset(
        "endolab.experiments.oblique:dataset_params",
        "endolab.experiments.oblique:record_dataset",
        "oblique_000",
        "paper 000: the freehand calibration and Experiment 3 (NDI emulator, Aurora profile)",
    ),
    "001": Dataset(
        "endolab.experiments.board_motion:dataset_params",
        "endolab.experiments.board_motion:record_dataset",
        "board_motion_001",
        "paper 001: the three layouts' timed motion scripts (NDI emulator, Polaris Spectra profile)",
    ),
    "002": Dataset(
        "endolab.experiments.progressive:dataset_params",
        "endolab.experiments.progressive:record_dataset",
        "progressive_002",
        "paper 002: pivot, probe and 70 stereo views of the dot (NDI emulator, Polaris Spectra profile)",
    ),
}


def get_study(spec: str, *, fast: bool = False):
    """The study named ``spec`` in :data:`STUDIES` (or a ``module:function`` path); see
    :meth:`endolab.studies.registry.Catalogue.get`."""
    return STUDIES.get(spec, fast=fast)
