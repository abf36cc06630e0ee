"""What the pattern detectors return and what they share: :class:`Detection`, :class:`FovCircle`, the
checks of their inputs (images, field-of-view masks, integers), bilinear sampling and the mask's crop.

Image coordinates are OpenCV's: pixel ``(u, v)`` with the origin at the centre of the top-left pixel,
``v`` down.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Mapping

import cv2
import numpy as np

from .._validate import check_positive
from ..errors import InputError

WHITE = 255  # grey level of white paper in 8-bit images
MIN_CONTRAST_DN = 8.0  # least contrast of a feature (X-junction, dot), grey levels


def check_int(value, name: str, minimum: int) -> int:
    """``value`` as an ``int`` >= ``minimum`` (bools refused); an InputError naming ``name`` otherwise."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise InputError(f"{name} must be an integer >= {minimum}; got {value!r}")
    if int(value) < minimum:
        raise InputError(f"{name} must be >= {minimum}; got {value}")
    return int(value)


def as_gray(image, name: str = "image") -> np.ndarray:
    """Return ``image`` as a contiguous 2-D uint8 array: grey (H, W) or (H, W, 1) as it is, BGR (H, W, 3) or
    BGRA (H, W, 4) converted to grey; any strides (views, crops, flipped arrays).

    Refused by name (:class:`~endolab.errors.InputError`, saying what to change): other shapes, empty
    images and images under 16 x 16 px, and other dtypes (16-bit, float, bool), which need an 8-bit
    conversion whose scale only the caller knows.
    """
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    if img.ndim not in (2, 3) or (img.ndim == 3 and img.shape[2] not in (3, 4)):
        raise InputError(
            f"{name} must be a grey (H, W), colour (H, W, 3) or BGRA (H, W, 4) image; got shape {img.shape}"
        )
    if img.size == 0:
        raise InputError(f"{name} is empty (shape {img.shape}); pass the camera frame")
    if min(img.shape[:2]) < 16:
        raise InputError(
            f"{name} is too small to hold a pattern: shape {img.shape}; need at least 16 x 16 px"
        )
    if img.dtype != np.uint8:
        if img.dtype == bool:
            hint = "convert a mask with (x * 255).astype(numpy.uint8)"
        elif np.issubdtype(img.dtype, np.integer):
            hint = (
                "scale it to 8 bits first, e.g. (x >> 8).astype(numpy.uint8) for 16-bit data, or "
                "cv2.normalize(x, None, 0, 255, cv2.NORM_MINMAX, cv2.CV_8U)"
            )
        else:
            hint = "convert with numpy.clip(x, 0, 255).astype(numpy.uint8)"
        raise InputError(f"{name} must be uint8 (0..255); got dtype {img.dtype}; {hint}")
    if img.ndim == 3:
        code = cv2.COLOR_BGR2GRAY if img.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
        return cv2.cvtColor(np.ascontiguousarray(img), code)
    return np.ascontiguousarray(img)


def resolve_mask(fov_mask, shape: tuple[int, int], margin_px: float = 0.0) -> np.ndarray | None:
    """``fov_mask`` (None, bool/uint8 image, or FovCircle) as a bool (H, W) array or None."""
    if fov_mask is None:
        return None
    if isinstance(fov_mask, FovCircle):
        return fov_mask.mask((shape[1], shape[0]), margin_px=margin_px)
    m = np.asarray(fov_mask)
    if m.shape != tuple(shape):
        raise InputError(f"fov_mask must have the image's shape {tuple(shape)}; got {m.shape}")
    if m.dtype != bool and not np.issubdtype(m.dtype, np.integer):
        raise InputError(f"fov_mask must be boolean (or 0/1 integers); got dtype {m.dtype}")
    m = m.astype(bool)
    if not m.any():
        raise InputError("fov_mask is empty (all False); pass the field of view as True pixels")
    if margin_px > 0:
        k = int(math.ceil(margin_px))
        m = (
            cv2.erode(
                m.astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * k + 1, 2 * k + 1))
            )
            > 0
        )
    return m


def read_only(a: np.ndarray) -> np.ndarray:
    """A read-only copy of ``a``."""
    a = np.array(a, copy=True)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class Detection:
    """Points of a pattern found in one image, with their ids and object coordinates.

    Attributes
    ----------
    pattern : Chessboard, CharucoBoard, DotGrid or SingleDot
        The pattern that was detected.
    ids : numpy.ndarray, shape (M,), int64
        Point ids (see the pattern's ``ids``); relative for partial chessboards (``absolute_ids``).
    image_points : numpy.ndarray, shape (M, 2), float64
        Pixel coordinates (px; origin at the centre of the top-left pixel, ``v`` down).
    object_points : numpy.ndarray, shape (M, 3), float64
        The same points in the ``grid`` frame (mm, ``z = 0``), i.e. ``pattern.points_grid[ids]``.
    absolute_ids : bool
        True when ``ids`` identify the physical points of the pattern. False for a partial view of
        a plain chessboard: then ``object_points`` equal the true positions moved by a symmetry of
        the square lattice (whole-square translation, rotation by a multiple of 90 deg).
    coverage : float
        Fraction of the pattern's points that were detected, ``M / N``.
    image_size : tuple of int
        ``(width, height)`` of the image, px.
    grid_indices : numpy.ndarray, shape (M, 2), int64, or None
        ``(column, row)`` lattice labels for chessboard-like patterns (consistent with ``ids``).
    diagnostics : Mapping[str, Any]
        What the detector saw and checked (method, counts, check scores, timings are *not* stored).
    """

    pattern: Any
    ids: np.ndarray
    image_points: np.ndarray
    object_points: np.ndarray
    absolute_ids: bool
    coverage: float
    image_size: tuple[int, int]
    grid_indices: np.ndarray | None = None
    diagnostics: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        object.__setattr__(self, "ids", read_only(np.asarray(self.ids, dtype=np.int64)))
        object.__setattr__(self, "image_points", read_only(np.asarray(self.image_points, dtype=np.float64)))
        object.__setattr__(self, "object_points", read_only(np.asarray(self.object_points, dtype=np.float64)))
        if self.grid_indices is not None:
            object.__setattr__(self, "grid_indices", read_only(np.asarray(self.grid_indices, dtype=np.int64)))
        object.__setattr__(self, "diagnostics", MappingProxyType(dict(self.diagnostics)))

    @property
    def n_corners(self) -> int:
        """Number of detected points ``M``."""
        return int(len(self.ids))


@dataclass(frozen=True)
class FovCircle:
    """The endoscope's circular field of view in an image (see :func:`fit_fov_circle`).

    Attributes
    ----------
    center_px : tuple of float
        Circle centre ``(u, v)``, px. Not the principal point (they differ by tens of px).
    radius_px : float
        Radius, px.
    n_edge_points : int
        Edge points found (one per ray that crossed the rim inside the sensor).
    n_inliers : int
        Edge points within the RANSAC tolerance of the final circle.
    rms_px : float
        RMS radial residual of the inliers, px.
    """

    center_px: tuple[float, float]
    radius_px: float
    n_edge_points: int = 0
    n_inliers: int = 0
    rms_px: float = 0.0

    def mask(self, image_size, margin_px: float = 0.0) -> np.ndarray:
        """Boolean image, True inside the circle shrunk by ``margin_px``.

        Parameters
        ----------
        image_size : tuple of int
            ``(width, height)``, px.
        margin_px : float
            Distance kept from the rim, px (>= 0).

        Returns
        -------
        numpy.ndarray, shape (height, width), bool
        """
        w, h = int(image_size[0]), int(image_size[1])
        margin = check_positive(margin_px, "margin_px", allow_zero=True)
        yy, xx = np.ogrid[0:h, 0:w]
        r = self.radius_px - margin
        return (xx - self.center_px[0]) ** 2 + (yy - self.center_px[1]) ** 2 <= r * r


def make_detection(
    pattern, ids, image_points, image_shape, *, absolute_ids=True, grid_indices=None, diagnostics=None
) -> Detection:
    """The :class:`Detection` of ``pattern``'s points ``ids`` found at ``image_points``, sorted by id.

    Parameters
    ----------
    pattern : Chessboard, CharucoBoard, DotGrid or SingleDot
    ids : array_like of int, shape (M,)
    image_points : array_like, shape (M, 2)
        px.
    image_shape : tuple of int
        ``(height, width)`` of the image, px.
    absolute_ids : bool
    grid_indices : array_like of int, shape (M, 2), optional
    diagnostics : dict, optional

    Returns
    -------
    Detection
    """
    ids = np.asarray(ids, dtype=np.int64)
    order = np.argsort(ids, kind="stable")
    gi = None if grid_indices is None else np.asarray(grid_indices)[order]
    return Detection(
        pattern=pattern,
        ids=ids[order],
        image_points=np.asarray(image_points, dtype=np.float64)[order],
        object_points=pattern.points_grid[ids[order]],
        absolute_ids=bool(absolute_ids),
        coverage=float(len(ids) / pattern.n_points),
        image_size=(int(image_shape[1]), int(image_shape[0])),
        grid_indices=gi,
        diagnostics=diagnostics or {},
    )


def bilinear(img_f: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Bilinear samples of a float32 image at (N, 2) points (px); edge pixels replicate outside."""
    pts = np.asarray(pts, dtype=np.float32).reshape(-1, 2)
    n = len(pts)
    if n == 0:
        return np.zeros(0)
    width = 4096
    rows = -(-n // width)
    buf = np.zeros((rows * width, 2), np.float32)
    buf[:n] = pts
    out = cv2.remap(
        img_f, buf.reshape(rows, width, 2), None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    )
    return out.reshape(-1)[:n].astype(np.float64)


def _mask_bbox(mask: np.ndarray, shape, pad: int):
    """Bounding box ``(x0, y0, x1, y1)`` (exclusive end) of the True pixels, padded, clipped to the image."""
    cols, rows = np.flatnonzero(mask.any(axis=0)), np.flatnonzero(mask.any(axis=1))
    x0, y0 = max(int(cols[0]) - pad, 0), max(int(rows[0]) - pad, 0)
    return x0, y0, min(int(cols[-1]) + pad + 1, shape[1]), min(int(rows[-1]) + pad + 1, shape[0])


def crop_to_mask(gray: np.ndarray, mask: np.ndarray | None, pad: int = 8):
    """``(x0, y0, crop)``: ``gray`` cut to the mask's bounding box padded by ``pad`` px (all of it
    without a mask); ``crop`` is a view, its pixel ``(0, 0)`` is image pixel ``(x0, y0)``."""
    if mask is None:
        return 0, 0, gray
    x0, y0, x1, y1 = _mask_bbox(mask, gray.shape, pad)
    return x0, y0, gray[y0:y1, x0:x1]


@dataclass(frozen=True)
class ReferenceAgreement:
    """How a :class:`Detection` agrees with reference corners (:func:`compare_with_reference`).

    Attributes
    ----------
    recall : float
        Fraction of the reference ids the detection returned.
    n_found, n_reference : int
        Reference ids returned; reference ids.
    wrong_ids : numpy.ndarray of int
        Ids returned at a place other than their reference corner (farther than the tolerance), or
        not in the reference.
    median_px, max_px : float
        Distance of the returned corners to their reference corners, px (NaN without any).
    """

    recall: float
    n_found: int
    n_reference: int
    wrong_ids: np.ndarray
    median_px: float
    max_px: float


def compare_with_reference(
    det: Detection, ids, image_points, tol_squares: float = 0.25
) -> ReferenceAgreement:
    """Compare ``det`` with reference corners ``ids`` (M,) at ``image_points`` (M, 2) px.

    A returned id is wrong when its corner lies farther than ``tol_squares`` squares from the reference
    corner of that id (a square: the median distance from a reference corner to its nearest other one),
    or when the reference has no such id: a mislabelled corner is a whole square away.
    """
    ref_ids = np.asarray(ids, dtype=np.int64).ravel()
    ref_uv = np.asarray(image_points, dtype=np.float64).reshape(-1, 2)
    d = np.linalg.norm(ref_uv[:, None, :] - ref_uv[None, :, :], axis=2)
    np.fill_diagonal(d, np.inf)
    square = float(np.median(d.min(axis=1))) if len(ref_uv) > 1 else np.inf
    pos = {int(i): k for k, i in enumerate(ref_ids)}
    known = np.array([int(i) in pos for i in det.ids], bool)
    err = np.full(det.n_corners, np.inf)
    if known.any():
        k = np.array([pos[int(i)] for i in det.ids[known]])
        err[known] = np.linalg.norm(det.image_points[known] - ref_uv[k], axis=1)
    wrong = det.ids[err > tol_squares * square]
    found = int(np.isin(ref_ids, det.ids).sum())
    good = err[np.isfinite(err)]
    return ReferenceAgreement(
        recall=found / max(len(ref_ids), 1),
        n_found=found,
        n_reference=int(len(ref_ids)),
        wrong_ids=read_only(wrong),
        median_px=float(np.median(good)) if len(good) else float("nan"),
        max_px=float(good.max()) if len(good) else float("nan"),
    )
