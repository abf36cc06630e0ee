"""The chessboard lattice in an image: photometric checks of a corner labelling and lattice-sized
corner localisation.

A reprojection RMS cannot reveal a wrong labelling (a skipped-row or knight-step sub-lattice is itself
a perfect projective grid); the pixels can: :func:`check_chessboard_labelling` tests that every
labelled corner is an X-junction (:func:`x_junction`) with a polarity that alternates with ``c + r``
and that every labelled cell is a uniform square of the colour its corner predicts
(:func:`lattice_scores`). :func:`subpix` runs ``cornerSubPix`` with a half-window from the local
square size (:func:`square_px`). Used by the chessboard and ChArUco detectors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from .._validate import as_float_array
from ..errors import InputError
from .detection import MIN_CONTRAST_DN, as_gray, bilinear, read_only

# Quadrant sample offsets, in units of the local lattice vectors (ex, ey) from the corner: an inner
# ring (a quarter cell out) and an outer ring (half a cell out, beyond the cornerSubPix window).
_QUAD_OFFSETS = np.array([(0.25, 0.25), (0.35, 0.2), (0.2, 0.35), (0.45, 0.45), (0.5, 0.3), (0.3, 0.5)])
_QUAD_SIGNS = np.array([(1, 1), (-1, 1), (-1, -1), (1, -1)])  # q1 (+,+), q2 (-,+), q3 (-,-), q4 (+,-)
_CELL_UV = np.array([(u, v) for v in (0.3, 0.5, 0.7) for u in (0.3, 0.5, 0.7)])
X_SCORE_MIN = 0.4  # every quadrant sample at least 0.4 x half the contrast on its side of the mid level
_CELL_RANGE_MAX = 0.4  # largest grey range inside a cell, as a fraction of the local contrast
TOLERANT_EDGE_DEV = 0.8  # tolerant test: largest edge-sample deviation from their median, / half contrast
EDGE_SLACK_PX = 0.5  # edge samples: also tried this far either side across the edge, px
OPEN_SIDE_REACH = 0.2  # farthest quadrant sample on a side without lattice neighbour, squares
_OPEN_EDGE_OFFSETS = np.array([0.1, 0.15])  # the edge samples on such a side, squares


def _open_side_offsets(open_sides: np.ndarray):
    """Quadrant sample offsets (4, M, n_off) in multiples of ex and ey: :data:`_QUAD_OFFSETS` with the
    component towards an open side (``open_sides`` (M, 4): +ex, -ex, +ey, -ey) capped at
    :data:`OPEN_SIDE_REACH`."""
    cap_x = np.where(open_sides[:, [0, 1, 1, 0]], OPEN_SIDE_REACH, np.inf).T  # (4 quadrants, M)
    cap_y = np.where(open_sides[:, [2, 2, 3, 3]], OPEN_SIDE_REACH, np.inf).T
    ox = _QUAD_SIGNS[:, None, None, 0] * np.minimum(_QUAD_OFFSETS[None, None, :, 0], cap_x[..., None])
    oy = _QUAD_SIGNS[:, None, None, 1] * np.minimum(_QUAD_OFFSETS[None, None, :, 1], cap_y[..., None])
    return ox, oy


def x_junction(img_f: np.ndarray, p: np.ndarray, ex: np.ndarray, ey: np.ndarray, open_sides=None):
    """X-junction test at corners ``p`` (M, 2) with lattice vectors ``ex``, ``ey`` (M, 2) px.

    ``open_sides`` (M, 4) bool, optional: the test tolerant of real cameras. The sides ``+ex, -ex, +ey,
    -ey`` marked True have no labelled lattice neighbour (the board's outermost corners, whose border
    squares a paper's edge may cut to a fraction of a square): there every sample stays within
    :data:`OPEN_SIDE_REACH` of a square from the corner (the edge samples within 0.1 and 0.15). And the
    edge samples are compared with their own median instead of ``mid``, and may be
    :data:`TOLERANT_EDGE_DEV` of half the contrast from it: a camera's tone curve (gamma, an over-exposed
    white that blooms into the black) moves the grey level on a blurred edge away from the mean of the
    two squares, the same on all four edges, and JPEG and a lattice direction a few degrees off the edge
    spread them (the quadrant pairs still reject a point part-way along an edge). Without it (the
    default) every side is sampled in full and the edges are compared with ``mid``.

    The four diagonal quadrants are sampled on two rings (:data:`_QUAD_OFFSETS`). With ``A``, ``B``
    the mean grey levels of the diagonal pairs (+,+)/(-,-) and (-,+)/(+,-) and ``mid = (A + B) / 2``:

    * ``score`` (M,): the smaller of (a) the smallest signed distance of any quadrant sample from
      ``mid`` towards its pair's side and (b) one minus the largest distance from ``mid`` of the
      samples on the four edges (0.2 and 0.3 of the way to the lattice neighbours, each the nearest to
      ``mid`` of itself and the samples :data:`EDGE_SLACK_PX` either side across the edge), both over
      ``|A - B| / 2``; 1 for an ideal X, <= 0 when a quadrant is cut by an edge, the field of view's
      rim or another corner, or when the point is off the edges' crossing;
    * ``polarity`` (M,): ``sign(A - B)``, +1 when the (+ex, +ey) quadrant is bright;
    * ``contrast`` (M,): ``|A - B|``, grey levels; ``mid`` (M,).
    """
    m = len(p)
    n_off = len(_QUAD_OFFSETS)
    if open_sides is None:
        ox = _QUAD_SIGNS[:, None, 0] * _QUAD_OFFSETS[None, :, 0]  # (4, n_off) multiples of ex
        oy = _QUAD_SIGNS[:, None, 1] * _QUAD_OFFSETS[None, :, 1]
        pts = (
            p[None, :, None, :]
            + ox[:, None, :, None] * ex[None, :, None, :]
            + oy[:, None, :, None] * ey[None, :, None, :]
        )
    else:
        ox, oy = _open_side_offsets(np.asarray(open_sides, bool))  # (4, M, n_off)
        pts = (
            p[None, :, None, :] + ox[..., None] * ex[None, :, None, :] + oy[..., None] * ey[None, :, None, :]
        )
    q = bilinear(img_f, pts.reshape(-1, 2)).reshape(4, m, n_off)
    a = (q[0].mean(axis=1) + q[2].mean(axis=1)) / 2
    b = (q[1].mean(axis=1) + q[3].mean(axis=1)) / 2
    diff = a - b
    sign = np.where(diff >= 0, 1.0, -1.0)
    mid = (a + b) / 2
    pair_a = np.minimum(q[0].min(axis=1) - mid, q[2].min(axis=1) - mid) * (sign > 0) + np.minimum(
        mid - q[0].max(axis=1), mid - q[2].max(axis=1)
    ) * (sign < 0)
    pair_b = np.minimum(mid - q[1].max(axis=1), mid - q[3].max(axis=1)) * (sign > 0) + np.minimum(
        q[1].min(axis=1) - mid, q[3].min(axis=1) - mid
    ) * (sign < 0)
    contrast = np.abs(diff)
    half = np.maximum(contrast / 2, 1e-9)
    # the four edges run from the corner towards its lattice neighbours: samples on them are at the
    # mid level only if the corner sits on both edge lines (rejects cornerSubPix's false fixed points
    # part-way along an edge of a strongly sheared square)
    e_off = np.array([0.2, 0.3])
    if open_sides is None:
        e_pts = np.concatenate(
            [
                p[:, None, :] + sgn * e_off[None, :, None] * v[:, None, :]
                for v in (ex, ey)
                for sgn in (1.0, -1.0)
            ],
            axis=1,
        )
    else:  # sides in the order +ex, -ex, +ey, -ey; (M, 4, 2) offsets along each side's vector
        off = (
            np.where(open_sides[:, :, None], _OPEN_EDGE_OFFSETS, e_off)
            * np.array([1.0, -1.0, 1.0, -1.0])[:, None]
        )
        vec = np.stack([ex, ex, ey, ey], axis=1)  # (M, 4, 2)
        e_pts = (p[:, None, None, :] + off[..., None] * vec[:, :, None, :]).reshape(m, -1, 2)
    e_val = _edge_values(img_f, e_pts, ex, ey, mid)
    if open_sides is None:
        edge_term = 1.0 - np.abs(e_val - mid[:, None]).max(axis=1) / half
    else:  # within TOLERANT_EDGE_DEV of half the contrast from their median passes X_SCORE_MIN
        edge_dev = np.abs(e_val - np.median(e_val, axis=1, keepdims=True)).max(axis=1) / half
        edge_term = 1.0 - edge_dev * (1.0 - X_SCORE_MIN) / TOLERANT_EDGE_DEV
    score = np.minimum(np.minimum(pair_a, pair_b) / half, edge_term)
    return score, sign.astype(np.int64), contrast, mid


def _edge_values(img_f, e_pts, ex, ey, mid):
    """Grey levels at the edge samples ``e_pts`` (M, 8, 2), two on each side in the order +ex, -ex, +ey,
    -ey: of the sample at the point and those :data:`EDGE_SLACK_PX` either side across the side's
    direction, the one nearest ``mid``.

    The side's direction is the lattice vector, a chord to the neighbouring corner; perspective and lens
    distortion bend the real edge a little away from it, and a sharp camera's edge is 1-2 px wide, so a
    sample on the chord 0.2-0.3 of a square out can miss the edge's mid level by half its contrast. A
    sample within half a pixel across still finds it; a point part-way along an edge (the false fixed
    point the edge test rejects) has no edge across there at all.
    """
    m = len(e_pts)
    vals = bilinear(img_f, e_pts.reshape(-1, 2)).reshape(m, -1)
    vec = np.repeat(np.stack([ex, ex, ey, ey], axis=1), 2, axis=1)
    n = np.stack([-vec[..., 1], vec[..., 0]], axis=-1)
    n /= np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-9)
    best = vals
    for sgn in (-1.0, 1.0):
        v = bilinear(img_f, (e_pts + sgn * EDGE_SLACK_PX * n).reshape(-1, 2)).reshape(m, -1)
        best = np.where(np.abs(v - mid[:, None]) < np.abs(best - mid[:, None]), v, best)
    return best


def _cells(img_f: np.ndarray, p00, p10, p01, p11):
    """Grey range and mean inside quadrilateral cells (bilinear samples at 0.3/0.5/0.7)."""
    u, v = _CELL_UV[:, 0], _CELL_UV[:, 1]
    pts = (
        (1 - u)[None, :, None] * (1 - v)[None, :, None] * p00[:, None, :]
        + u[None, :, None] * (1 - v)[None, :, None] * p10[:, None, :]
        + (1 - u)[None, :, None] * v[None, :, None] * p01[:, None, :]
        + u[None, :, None] * v[None, :, None] * p11[:, None, :]
    )
    s = bilinear(img_f, pts.reshape(-1, 2)).reshape(len(p00), -1)
    return s.max(axis=1) - s.min(axis=1), s.mean(axis=1)


@dataclass(frozen=True)
class LatticeCheck:
    """Result of :func:`check_chessboard_labelling`.

    Attributes
    ----------
    ok : bool
        Every corner is an X-junction, the polarities alternate with ``c + r``, every labelled cell
        is uniform with the colour its corner predicts, and there is at least one cell.
    x_score : numpy.ndarray, shape (M,)
        X-junction score per corner (1 ideal; NaN where the lattice vectors are unknown).
    x_ok : numpy.ndarray, shape (M,), bool
        Corner passed the X-junction test (score and contrast).
    polarity_ok : numpy.ndarray, shape (M,), bool
        Corner's polarity agrees with the majority labelling ``pol = s0 (-1)^(c + r)``.
    n_cells : int
        Cells (label squares) with all four corners present.
    n_bad_cells : int
        Cells that are not uniform or have the wrong colour.
    reason : str
        Why ``ok`` is False ("" when it is True).
    """

    ok: bool
    x_score: np.ndarray
    x_ok: np.ndarray
    polarity_ok: np.ndarray
    n_cells: int
    n_bad_cells: int
    reason: str


def index_grid(labels: np.ndarray):
    lo = labels.min(axis=0)
    ext = labels.max(axis=0) - lo + 1
    idx = -np.ones((ext[1] + 2, ext[0] + 2), np.int64)  # [row, col] with a border of -1
    idx[labels[:, 1] - lo[1] + 1, labels[:, 0] - lo[0] + 1] = np.arange(len(labels))
    return idx, lo


def lattice_vectors(pts: np.ndarray, labels: np.ndarray):
    """Per-corner lattice vectors from labelled neighbours (central or one-sided differences)."""
    idx, lo = index_grid(labels)
    rr, cc = labels[:, 1] - lo[1] + 1, labels[:, 0] - lo[0] + 1
    out = []
    for dr, dc in ((0, 1), (1, 0)):
        fwd, bwd = idx[rr + dr, cc + dc], idx[rr - dr, cc - dc]
        v = np.full((len(pts), 2), np.nan)
        both = (fwd >= 0) & (bwd >= 0)
        v[both] = (pts[fwd[both]] - pts[bwd[both]]) / 2
        f_only = (fwd >= 0) & ~both
        v[f_only] = pts[fwd[f_only]] - pts[f_only]
        b_only = (bwd >= 0) & ~both
        v[b_only] = pts[b_only] - pts[bwd[b_only]]
        out.append(v)
    return out[0], out[1], idx, lo


def open_sides(labels: np.ndarray, idx: np.ndarray, lo: np.ndarray) -> np.ndarray:
    """(M, 4) bool: corner ``labels`` (M, 2) has no labelled neighbour at +c, -c, +r, -r (``idx``, ``lo``
    from :func:`index_grid`)."""
    rr, cc = labels[:, 1] - lo[1] + 1, labels[:, 0] - lo[0] + 1
    return np.column_stack([idx[rr, cc + 1], idx[rr, cc - 1], idx[rr + 1, cc], idx[rr - 1, cc]]) < 0


def lattice_scores(img_f, pts, labels, min_contrast, tolerant: bool = False):
    """X-junction, polarity and cell tests of a labelled corner set (see :class:`LatticeCheck`).

    ``tolerant``: :func:`x_junction`'s test for real cameras (``open_sides``: the sides of a corner without
    labelled neighbour are sampled only within :data:`OPEN_SIDE_REACH` of a square, so the board's
    outermost corners pass when the paper's edge cuts the border squares narrow; the edge samples are
    compared with their median).
    """
    ex, ey, idx, lo = lattice_vectors(pts, labels)
    known = np.isfinite(ex).all(axis=1) & np.isfinite(ey).all(axis=1)
    score = np.full(len(pts), np.nan)
    pol = np.zeros(len(pts), np.int64)
    contrast = np.zeros(len(pts))
    mid = np.zeros(len(pts))
    if known.any():
        sides = open_sides(labels[known], idx, lo) if tolerant else None
        score[known], pol[known], contrast[known], mid[known] = x_junction(
            img_f, pts[known], ex[known], ey[known], sides
        )
    x_ok = known & (score >= X_SCORE_MIN) & (contrast >= min_contrast)
    parity = 1 - 2 * ((labels[:, 0] + labels[:, 1]) % 2)
    s = pol * parity
    s0 = 1 if np.sum(s[x_ok] > 0) >= np.sum(s[x_ok] < 0) else -1
    pol_ok = x_ok & (s == s0)
    # cells: corner (c, r) with (c+1, r), (c, r+1), (c+1, r+1) present
    rr, cc = labels[:, 1] - lo[1] + 1, labels[:, 0] - lo[0] + 1
    i10, i01, i11 = idx[rr, cc + 1], idx[rr + 1, cc], idx[rr + 1, cc + 1]
    has = (i10 >= 0) & (i01 >= 0) & (i11 >= 0)
    cell_corner = np.flatnonzero(has)
    bad = np.zeros(len(cell_corner), bool)
    if len(cell_corner):
        rng_, mean_ = _cells(img_f, pts[cell_corner], pts[i10[has]], pts[i01[has]], pts[i11[has]])
        quad = np.stack([cell_corner, i10[has], i01[has], i11[has]], axis=1)
        local_contrast = np.where(contrast[quad] > 0, contrast[quad], np.nan)
        lc = np.nanmean(np.where(np.isfinite(local_contrast), local_contrast, np.nan), axis=1)
        lm = np.nanmean(np.where(contrast[quad] > 0, mid[quad], np.nan), axis=1)
        expected_bright = (s0 * parity[cell_corner]) > 0  # the cell is the (+ex, +ey) quadrant of its corner
        lc = np.where(np.isfinite(lc), lc, min_contrast)
        lm = np.where(np.isfinite(lm), lm, np.nan)
        bad = (rng_ > _CELL_RANGE_MAX * lc) | ((mean_ > lm) != expected_bright) | ~np.isfinite(lm)
    return dict(
        score=score,
        x_ok=x_ok,
        pol_ok=pol_ok,
        s0=s0,
        contrast=contrast,
        ex=ex,
        ey=ey,
        cell_corner=cell_corner,
        bad_cell=bad,
    )


def global_contrast(img_f: np.ndarray, mask: np.ndarray | None) -> float:
    """5-95 % percentile range of the grey levels (inside the mask), from every 3rd pixel."""
    sub = img_f[::3, ::3]
    vals = sub[mask[::3, ::3]] if mask is not None else sub.ravel()
    if vals.size == 0:
        return 0.0
    lo, hi = np.percentile(vals, [5, 95])
    return float(hi - lo)


def histogram_contrast(gray: np.ndarray, mask: np.ndarray | None) -> float:
    """5-95 % range of the grey levels of a uint8 image (inside the mask), from the histogram of every
    3rd pixel."""
    sub = gray[::3, ::3]
    vals = sub[mask[::3, ::3]] if mask is not None else sub.ravel()
    hist = np.bincount(vals, minlength=256)
    total = hist.sum()
    if total == 0:
        return 0.0
    cdf = np.cumsum(hist) / total
    return float(np.searchsorted(cdf, 0.95) - np.searchsorted(cdf, 0.05))


def check_chessboard_labelling(
    image, image_points, grid_indices, *, min_contrast_dn: float | None = None
) -> LatticeCheck:
    """Check that labelled chessboard corners form the true square lattice (no skipped rows, no shear).

    A reprojection RMS cannot reveal a wrong labelling: a skipped-row or knight-step sub-lattice is
    itself a perfect projective grid (``specs/single_image_calibration.md`` section 5.3). The pixels
    can: with ``ex``, ``ey`` the local lattice vectors from labelled neighbours,

    1. every corner must be an X-junction: the grey levels a quarter of a cell away along the four
       diagonals (+ex +ey, -ex -ey vs. -ex +ey, +ex -ey) agree within each pair and differ between
       the pairs (:data:`X_SCORE_MIN`);
    2. the polarity (which diagonal pair is bright) must alternate with ``c + r``: a labelled step
       of two true squares keeps the polarity and is caught here;
    3. every cell spanned by four labelled corners must be uniform (grey range below
       :data:`_CELL_RANGE_MAX` of the local contrast) and have the colour its corner's polarity
       predicts: a cell made of two squares, or a sheared cell centred on a corner or an edge, is not.

    Parameters
    ----------
    image : numpy.ndarray, shape (H, W) or (H, W, 3), uint8
    image_points : array_like, shape (M, 2)
        Corner positions, px.
    grid_indices : array_like of int, shape (M,2)
        Their ``(column, row)`` labels; unique.
    min_contrast_dn : float, optional
        Least X-junction contrast, grey levels; default ``max(8, 0.15 x`` the image's 5-95 %
        percentile range).

    Returns
    -------
    LatticeCheck
    """
    gray = as_gray(image)
    pts = as_float_array(image_points, "image_points", (None, 2), min_rows=4)
    lab = np.asarray(grid_indices)
    if lab.shape != pts.shape or not np.issubdtype(lab.dtype, np.integer):
        raise InputError(
            f"grid_indices must be integer labels of shape {pts.shape}; got {lab.shape} {lab.dtype}"
        )
    if len(np.unique(lab, axis=0)) != len(lab):
        raise InputError("grid_indices must be unique (one corner per label)")
    img_f = gray.astype(np.float32)
    if min_contrast_dn is None:
        min_contrast_dn = max(MIN_CONTRAST_DN, 0.15 * global_contrast(img_f, None))
    sc = lattice_scores(img_f, pts, lab.astype(np.int64), float(min_contrast_dn))
    n_cells, n_bad = len(sc["cell_corner"]), int(sc["bad_cell"].sum())
    reasons = []
    if not sc["x_ok"].all():
        reasons.append(f"{int((~sc['x_ok']).sum())} of {len(pts)} corners are not X-junctions")
    if not sc["pol_ok"][sc["x_ok"]].all():
        reasons.append(
            f"{int((~sc['pol_ok'][sc['x_ok']]).sum())} corners have the wrong polarity for their label "
            "(a labelled step spans an even number of squares)"
        )
    if n_bad:
        reasons.append(f"{n_bad} of {n_cells} labelled cells are not uniform squares of the right colour")
    if n_cells == 0:
        reasons.append("no labelled cell has all four corners")
    return LatticeCheck(
        ok=not reasons,
        x_score=read_only(sc["score"]),
        x_ok=read_only(sc["x_ok"]),
        polarity_ok=read_only(sc["pol_ok"]),
        n_cells=n_cells,
        n_bad_cells=n_bad,
        reason="; ".join(reasons),
    )


# ----------------------------------------------------------------------------------------------------
# corner localisation on the lattice
# ----------------------------------------------------------------------------------------------------


_SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 40, 0.005)
_HALF_WINDOWS = np.array([2, 3, 4, 5, 6, 7, 8, 10, 12, 14, 17, 20, 24, 28, 34, 40])


def subpix(gray: np.ndarray, pts: np.ndarray, half_win: np.ndarray) -> np.ndarray:
    """``cornerSubPix`` with a per-corner half-window (rounded down to a few sizes, one call per
    size), (M, 2) px."""
    out = np.array(pts, dtype=np.float64, copy=True)
    want = np.clip(np.floor(half_win), 2, 40)
    hw = _HALF_WINDOWS[np.searchsorted(_HALF_WINDOWS, want, side="right") - 1]
    for w in np.unique(hw):
        sel = np.flatnonzero(hw == w)
        c = out[sel].astype(np.float32).reshape(-1, 1, 2)
        out[sel] = cv2.cornerSubPix(gray, c, (int(w), int(w)), (-1, -1), _SUBPIX_CRITERIA).reshape(-1, 2)
    return out


def square_px(ex: np.ndarray, ey: np.ndarray) -> np.ndarray:
    """Shortest distance from a corner to its lattice neighbours (edge and diagonal), px."""
    return np.min(
        np.stack(
            [
                np.linalg.norm(ex, axis=1),
                np.linalg.norm(ey, axis=1),
                np.linalg.norm(ex + ey, axis=1) / math.sqrt(2),
                np.linalg.norm(ex - ey, axis=1) / math.sqrt(2),
            ]
        ),
        axis=0,
    )


def points_inside(pts: np.ndarray, shape, mask: np.ndarray | None, border: np.ndarray | float) -> np.ndarray:
    h, w = shape
    b = np.broadcast_to(np.asarray(border, dtype=float), (len(pts),))
    ok = (pts[:, 0] >= b) & (pts[:, 1] >= b) & (pts[:, 0] <= w - 1 - b) & (pts[:, 1] <= h - 1 - b)
    ok &= np.isfinite(pts).all(axis=1)
    if mask is not None and ok.any():
        ij = np.rint(pts[ok]).astype(int)
        ok[np.flatnonzero(ok)] = mask[ij[:, 1], ij[:, 0]]
    return ok


def neighbourhood_inside(p, ex, ey, shape, mask, hw, open_sides=None):
    """The corner's cornerSubPix window and its four diagonal half-cells lie in the image and mask.

    ``open_sides`` (M, 4) bool, optional (+ex, -ex, +ey, -ey): on those sides only the part the tolerant
    X-junction test samples, :data:`OPEN_SIDE_REACH` of a square, must lie inside (a corner half a
    square from the image's edge, whose outer neighbours are out of view).
    """
    ok = points_inside(p, shape, None, hw + 2)
    if open_sides is None:
        diag = np.concatenate([p + 0.5 * sx * ex + 0.5 * sy * ey for sx, sy in _QUAD_SIGNS])
    else:
        reach = np.where(open_sides, OPEN_SIDE_REACH, 0.5)  # (M, 4)
        rx, ry = reach[:, [0, 1, 1, 0]].T, reach[:, [2, 2, 3, 3]].T  # (4 quadrants, M)
        diag = np.concatenate(
            [
                p + (sx * rx[q])[:, None] * ex + (sy * ry[q])[:, None] * ey
                for q, (sx, sy) in enumerate(_QUAD_SIGNS)
            ]
        )
    return ok & points_inside(diag, shape, mask, 1.0).reshape(4, -1).all(axis=0)
