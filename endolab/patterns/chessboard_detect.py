"""Chessboard detection: a seed of verified corners, lattice growth, and the final whole-grid check.

A seed only starts the search: OpenCV's ``findChessboardCornersSB`` (its labelling checked by
:func:`~endolab.patterns.lattice.lattice_scores` and repaired with sub-lattice bases when it fails) or
the first 3 x 3 patch of Hessian saddle points that passes the lattice check. The grid then grows
ring by ring from verified corners (local-homography prediction from the 5 x 5 labelled
neighbourhood, ``cornerSubPix``, the X-junction and polarity test at every new corner), is checked
again as a whole and placed on the board (:func:`_place_on_board`). :meth:`Chessboard.detect
<endolab.patterns.Chessboard.detect>` calls :func:`detect_chessboard`; the guarantees are described in
:mod:`endolab.patterns`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from ..errors import DetectionError
from .corner_graph import edge_links, label_grid, saddle_points, working_scale
from .detection import MIN_CONTRAST_DN, Detection, bilinear, crop_to_mask, make_detection
from .lattice import (
    X_SCORE_MIN,
    global_contrast,
    histogram_contrast,
    index_grid,
    lattice_scores,
    lattice_vectors,
    neighbourhood_inside,
    open_sides,
    points_inside,
    square_px,
    subpix,
    x_junction,
)
from .neighbours import apply_homography, batched_homography

if TYPE_CHECKING:
    from .boards import Chessboard

_SUBPIX_FRACTION = 0.3  # cornerSubPix half-window / local square size (spec section 5.1)
# ... at a corner with an open side (tolerant test): the paper's edge may cut the border square at 0.3
_OPEN_SUBPIX_FRACTION = 0.15  # (within OPEN_SIDE_REACH: nothing but the X in the window)
_MAX_SHIFT_FRACTION = 0.25  # largest accepted move of a predicted corner / local square size
_MIN_SQUARE_PX = 8.0  # corners whose nearest lattice neighbour is closer are not localised reliably


class _Grid:
    """Working state of the lattice growth: corner positions indexed by label (row, col) + offset."""

    K = 2  # neighbourhood half-size (labels) of the local homography

    def __init__(self, max_extent: int):
        self.off = max_extent + self.K + 2
        g = 2 * self.off + 1
        self.P = np.full((g, g, 2), np.nan)
        self.tries = np.zeros((g, g), np.int64)

    def set(self, labels: np.ndarray, pts: np.ndarray):
        self.P[labels[:, 1] + self.off, labels[:, 0] + self.off] = pts

    def known(self) -> np.ndarray:
        return np.isfinite(self.P[..., 0])

    def labels_points(self):
        r, c = np.nonzero(self.known())
        return np.column_stack([c - self.off, r - self.off]), self.P[r, c]


_NEIGH = np.array(
    [
        (dc, dr)
        for dr in range(-_Grid.K, _Grid.K + 1)
        for dc in range(-_Grid.K, _Grid.K + 1)
        if (dc, dr) != (0, 0)
    ],
    dtype=np.float64,
)


def _predict(grid: _Grid, cells: np.ndarray):
    """Predict corners at label cells (B, 2) [row, col] from known neighbours by local homography.

    Returns predicted points (B, 2), lattice vectors ex, ey (B, 2) and a support mask (B,) (enough
    non-collinear neighbours).
    """
    rr = cells[:, 0, None] + _NEIGH[None, :, 1].astype(int)
    cc = cells[:, 1, None] + _NEIGH[None, :, 0].astype(int)
    pts = grid.P[rr, cc]
    valid = np.isfinite(pts[..., 0])
    lab = np.broadcast_to(_NEIGH, pts.shape)
    cnt = valid.sum(axis=1)

    # support: >= 5 neighbours spanning >= 2 rows and >= 2 columns (non-collinear)
    def spread(axis):
        v = np.where(valid, lab[..., axis], np.nan)
        return np.nanmax(v, axis=1) - np.nanmin(v, axis=1)

    with np.errstate(invalid="ignore"):
        ok = cnt >= 5
        ok[ok] &= (spread(0)[ok] >= 1) & (spread(1)[ok] >= 1)
    n = len(cells)
    p = np.full((n, 2), np.nan)
    ex = np.full((n, 2), np.nan)
    ey = np.full((n, 2), np.nan)
    if ok.any():
        w = valid[ok] / (1.0 + (lab[ok] ** 2).sum(axis=2))
        H = batched_homography(lab[ok], np.where(valid[ok, :, None], pts[ok], 0.0), w)
        p[ok], ex[ok], ey[ok] = apply_homography(H, np.zeros((int(ok.sum()), 2)))
    return p, ex, ey, ok & np.isfinite(p).all(axis=1)


def _test_candidates(gray, img_f, p_pred, ex, ey, expected_pol, mask, min_contrast, sides=None):
    """Refine predicted corners and test them; returns refined points and an acceptance mask.

    ``sides`` (B, 4) bool, optional: the corners' sides without a known neighbour (border-aware test,
    :func:`~endolab.patterns.lattice.x_junction`)."""
    sq = square_px(ex, ey)
    if sides is None:
        hw = np.maximum(_SUBPIX_FRACTION * sq, 2.0)
    else:
        hw = np.maximum(np.where(sides.any(axis=1), _OPEN_SUBPIX_FRACTION, _SUBPIX_FRACTION) * sq, 2.0)
    inside = neighbourhood_inside(p_pred, ex, ey, gray.shape, mask, hw, sides) & (sq >= _MIN_SQUARE_PX)
    p = np.full_like(p_pred, np.nan)
    acc = np.zeros(len(p_pred), bool)
    if not inside.any():
        return p, acc, inside
    sel = np.flatnonzero(inside)
    p[sel] = subpix(gray, p_pred[sel], hw[sel])
    moved = np.linalg.norm(p[sel] - p_pred[sel], axis=1)
    score, pol, contrast, _ = x_junction(
        img_f, p[sel], ex[sel], ey[sel], None if sides is None else sides[sel]
    )
    acc[sel] = (
        (moved <= _MAX_SHIFT_FRACTION * sq[sel])
        & (score >= X_SCORE_MIN)
        & (contrast >= min_contrast)
        & (pol == expected_pol[sel])
    )
    return p, acc, inside


def _grow(
    grid: _Grid,
    gray,
    img_f,
    s0: int,
    mask,
    min_contrast,
    region=None,
    max_rounds=400,
    tolerant=False,
    limit=None,
):
    """Grow the verified lattice ring by ring; ``s0`` fixes polarity = s0 * (-1)^(c + r).

    ``region`` (a convex polygon, px) optionally limits where new corners may be predicted.
    ``tolerant``: a new corner's sides without a known neighbour are tested within
    :data:`~endolab.patterns.lattice.OPEN_SIDE_REACH` of a square (narrow border squares), and the
    edge samples are compared with their median (:func:`~endolab.patterns.lattice.x_junction`).
    ``limit`` (``(cols, rows)``, optional): never grow the grid beyond a board of that size (in either
    orientation).
    """
    g = grid.P.shape[0]
    lo, hi = _Grid.K, g - _Grid.K - 1
    for _ in range(max_rounds):
        known = grid.known()
        # 8-neighbour frontier: the grid grows as a square (Chebyshev) ring, i.e. in fewer rounds
        front = cv2.dilate(known.astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
        front &= ~known & (grid.tries < 2)
        front[:lo, :] = front[hi + 1 :, :] = False
        front[:, :lo] = front[:, hi + 1 :] = False
        if limit is not None:
            front &= _within_board(known, front, limit)
        cells = np.argwhere(front)
        if len(cells) == 0:
            break
        p_pred, ex, ey, ok = _predict(grid, cells)
        if region is not None:
            ok[ok] = [cv2.pointPolygonTest(region, (float(x), float(y)), True) >= -2.0 for x, y in p_pred[ok]]
        cells, p_pred, ex, ey = cells[ok], p_pred[ok], ex[ok], ey[ok]
        if len(cells) == 0:
            break
        grid.tries[cells[:, 0], cells[:, 1]] += 1
        lab_sum = (cells[:, 0] - grid.off) + (cells[:, 1] - grid.off)
        expected = s0 * (1 - 2 * (lab_sum % 2))
        sides = None
        if tolerant:
            r_, c_ = cells[:, 0], cells[:, 1]
            sides = ~np.column_stack(
                [known[r_, c_ + 1], known[r_, c_ - 1], known[r_ + 1, c_], known[r_ - 1, c_]]
            )
        p, acc, inside = _test_candidates(gray, img_f, p_pred, ex, ey, expected, mask, min_contrast, sides)
        grid.tries[cells[~inside, 0], cells[~inside, 1]] = 99  # outside the image or the FOV: never again
        if not acc.any():
            break  # nothing changed: further rounds would test the same predictions
        grid.P[cells[acc, 0], cells[acc, 1]] = p[acc]


def _within_board(known: np.ndarray, front: np.ndarray, limit) -> np.ndarray:
    """Frontier cells (bool, like ``known``) whose addition keeps the grid within a ``limit`` =
    ``(cols, rows)`` board in one of its two orientations."""
    rows, cols = np.flatnonzero(known.any(axis=1)), np.flatnonzero(known.any(axis=0))
    r = np.arange(known.shape[0])[:, None]
    c = np.arange(known.shape[1])[None, :]
    ext_r = np.maximum(rows[-1], r) - np.minimum(rows[0], r) + 1
    ext_c = np.maximum(cols[-1], c) - np.minimum(cols[0], c) + 1
    nc, nr = limit
    return front & (((ext_c <= nc) & (ext_r <= nr)) | ((ext_c <= nr) & (ext_r <= nc)))


# ----------------------------------------------------------------------------------------------------
# seeds
# ----------------------------------------------------------------------------------------------------


def _seed_from_sb(gray, mask, pattern, scale, flags):
    """Run findChessboardCornersSB (downscaled, in the mask's bounding box); corners in full-res px
    and their (col, row) labels from the meta layout. Returns (points, labels, attempts)."""
    x0, y0, roi = crop_to_mask(gray, mask)
    fl = cv2.CALIB_CB_LARGER | cv2.CALIB_CB_EXHAUSTIVE if flags is None else int(flags)
    # (3, 3) is faster but SB then often returns irregular labellings; (5, 5) is what the spec used
    size = (min(5, pattern.inner_cols, pattern.inner_rows),) * 2
    plan = [(scale, fl, size)] + ([(1.0, fl, size)] if scale < 1 else [])
    attempts = []
    for s, fl, size in plan:
        img = roi if s == 1.0 else cv2.resize(roi, None, fx=s, fy=s, interpolation=cv2.INTER_AREA)
        if min(img.shape) < 32:
            continue
        ok, corners, meta = cv2.findChessboardCornersSBWithMeta(img, size, fl)
        attempts.append(f"scale {s:g}, flags {fl}, size {size}: {'found' if ok else 'nothing'}")
        if ok and corners is not None and meta is not None:
            rows, cols = meta.shape[:2]
            c = corners.reshape(-1, 2).astype(np.float64)
            if len(c) != rows * cols:
                continue
            fx, fy = img.shape[1] / roi.shape[1], img.shape[0] / roi.shape[0]
            pts = np.column_stack([(c[:, 0] + 0.5) / fx - 0.5 + x0, (c[:, 1] + 0.5) / fy - 0.5 + y0])
            r, cc = np.divmod(np.arange(rows * cols), cols)
            return pts, np.column_stack([cc, r]), attempts
    return None, None, attempts


def _basis_candidates(e1: np.ndarray, e2: np.ndarray):
    """Lattice bases (b1, b2) that refine the SB steps (e1, e2): identity, shears, index-2 and index-4
    sub-lattices (skipped rows or columns, knight steps), finest-plausible first."""
    coef = (-1.0, -0.5, 0.0, 0.5, 1.0)
    vecs = [(a, b) for a in coef for b in coef if (a, b) != (0.0, 0.0)]
    det0 = e1[0] * e2[1] - e1[1] * e2[0]
    out = []
    for i, (a1, b1) in enumerate(vecs):
        for a2, b2 in vecs[i + 1 :]:
            det = a1 * b2 - a2 * b1  # area of (b1, b2) in units of area(e1, e2)
            if abs(det) not in (1.0, 0.5, 0.25):
                continue
            v1, v2 = a1 * e1 + b1 * e2, a2 * e1 + b2 * e2
            n1, n2 = np.linalg.norm(v1), np.linalg.norm(v2)
            cos = abs(v1 @ v2) / (n1 * n2)
            if max(n1, n2) > 3 * min(n1, n2) or cos > 0.9:
                continue
            if det * det0 < 0:
                v2 = -v2
            out.append(({0.5: 0, 1.0: 1, 0.25: 2}[abs(det)], n1 + n2, v1, v2, ((a1, b1), (a2, b2))))
    out.sort(key=lambda t: (t[0], t[1]))  # index 2 (skipped rows, knight steps), then shears, then index 4
    seen, uniq = set(), []
    for _, _, v1, v2, c in out:
        key = tuple(np.round(np.concatenate([v1, v2]), 3))
        if key not in seen and tuple(np.round(np.concatenate([v2, v1]), 3)) not in seen:
            seen.add(key)
            uniq.append((v1, v2, c))
    return uniq


def _test_patch(gray, img_f, p0, b1, b2, mask, min_contrast):
    """Is (b1, b2) the square lattice at corner p0? Tests a 3 x 3 patch of corners and its 4 cells."""
    lab = np.array([(i, j) for j in (-1, 0, 1) for i in (-1, 0, 1)])
    pred = p0 + lab[:, :1] * b1 + lab[:, 1:] * b2
    ex, ey = np.tile(b1, (9, 1)), np.tile(b2, (9, 1))
    sq = square_px(ex, ey)
    hw = np.maximum(_SUBPIX_FRACTION * sq, 2.0)
    if sq[0] < _MIN_SQUARE_PX or not neighbourhood_inside(pred, ex, ey, gray.shape, mask, hw).all():
        return None
    p = subpix(gray, pred, hw)
    if (np.linalg.norm(p - pred, axis=1) > _MAX_SHIFT_FRACTION * sq).any():
        return None
    sc = lattice_scores(img_f, p, lab, min_contrast)
    if sc["x_ok"].all() and sc["pol_ok"].all() and len(sc["cell_corner"]) == 4 and not sc["bad_cell"].any():
        return lab, p, sc["s0"]
    return None


def _repair_seed(gray, img_f, pts, labels, mask, min_contrast):
    """Find the true lattice at a good SB corner by trying sub-lattice bases (spec section 5.1)."""
    idx, lo = index_grid(labels)
    centre = pts.mean(axis=0)
    order = np.argsort(np.linalg.norm(pts - centre, axis=1))
    tried = 0
    for k in order:
        c, r = labels[k] - lo + 1
        if min(idx[r, c + 1], idx[r, c - 1], idx[r + 1, c], idx[r - 1, c]) < 0:
            continue
        e1 = (pts[idx[r, c + 1]] - pts[idx[r, c - 1]]) / 2
        e2 = (pts[idx[r + 1, c]] - pts[idx[r - 1, c]]) / 2
        for b1, b2, coef in _basis_candidates(e1, e2):
            res = _test_patch(gray, img_f, pts[k], b1, b2, mask, min_contrast)
            if res is not None:
                return res + (coef,)
        tried += 1
        if tried >= 5:
            break
    return None


_ROTS = [
    np.array([[1, 0], [0, 1]]),
    np.array([[0, -1], [1, 0]]),
    np.array([[-1, 0], [0, -1]]),
    np.array([[0, 1], [-1, 0]]),
]


def _place_on_board(labels: np.ndarray, pol: np.ndarray, cols: int, rows: int, down=None):
    """Map lattice labels to board inner-corner labels: orientation-preserving lattice symmetries
    (rotation by k x 90 deg, then a translation) that fit the board and match the square colours.

    ``pol`` is the measured polarity per corner (+1 when the (+c, +r) quadrant is bright); on the
    board the (+c, +r) quadrant of corner (c, r) is black when c + r is even.

    The ids are absolute when one placement fits, or when every placement that fits is another one
    turned by a symmetry of the board itself (a board whose ``cols + rows`` is even looks the same
    turned by 180 deg, a square one with an odd side by 90 deg: no image can tell them apart). Of those
    the one is kept whose board ``+r`` direction points most down the image (OpenCV's rule for such
    boards: row 0 above the last row); ``down`` (2,) is the image component ``v`` of the lattice steps
    ``+c``, ``+r`` of ``labels`` (without it the first placement is kept).
    Returns (board labels (M, 2), absolute (bool), n_placements) or None if nothing fits.
    """
    placements, n_total = [], 0
    for k, Rk in enumerate(_ROTS):
        lab = labels @ Rk.T
        lab = lab - lab.min(axis=0)
        ext = lab.max(axis=0) + 1
        if ext[0] > cols or ext[1] > rows:
            continue
        # rotating by 90 deg swaps which diagonal pair is the (+c, +r) quadrant (polarity flips)
        pol_k = pol[0] * (-1) ** k
        # offsets (ox, oy) put corner 0 at (c0 + ox, r0 + oy), whose board polarity is -1 when the sum is even
        ox, oy = np.meshgrid(np.arange(cols - ext[0] + 1), np.arange(rows - ext[1] + 1))
        even = (lab[0, 0] + lab[0, 1] + ox + oy) % 2 == 0
        match = even if pol_k == -1 else ~even
        n_total += int(match.sum())
        for iy, ix in np.argwhere(match)[:4]:  # row-major: the smallest offset, columns first
            placements.append((k, lab + np.array([ox[iy, ix], oy[iy, ix]])))
    if not placements:
        return None
    k0, first = placements[0]
    if n_total == 1 or n_total > 4 or not all(_board_symmetric(first, q, cols, rows) for _, q in placements):
        return first, n_total == 1, n_total
    if down is not None:  # the board's +r step in the image: R_k^T (0, 1) in the lattice steps of labels
        k0, first = max(placements, key=lambda kp: float(_ROTS[kp[0]].T[:, 1] @ down))
    return first, True, n_total


def _board_symmetric(a: np.ndarray, b: np.ndarray, cols: int, rows: int) -> bool:
    """Are board labels ``b`` the labels ``a`` turned by a rotation that maps the board onto itself?"""
    turned = [a, np.column_stack([cols - 1 - a[:, 0], rows - 1 - a[:, 1]])]
    if cols == rows:
        turned += [
            np.column_stack([cols - 1 - a[:, 1], a[:, 0]]),
            np.column_stack([a[:, 1], rows - 1 - a[:, 0]]),
        ]
    return any(np.array_equal(b, t) for t in turned)


def detect_chessboard(pattern: Chessboard, gray, mask, scale, grow, sb_flags, min_corners, seed) -> Detection:
    """Detect ``pattern`` in ``gray`` from one seed (``"sb"`` or ``"saddle"``); the checked arguments of
    :meth:`Chessboard.detect <endolab.patterns.Chessboard.detect>` (``mask``: bool (H, W) or None)."""
    img_f = gray.astype(np.float32)
    min_contrast = max(MIN_CONTRAST_DN, 0.15 * global_contrast(img_f, mask))
    grid = _Grid(max(pattern.inner_cols, pattern.inner_rows))
    diag: dict[str, Any] = {"seed": seed}
    region = None
    if seed == "saddle":
        res = _seed_saddle_pyramid(gray, img_f, mask, scale, min_contrast, diag)
        if res is None:
            raise DetectionError(
                "no verified 3 x 3 block of chessboard corners "
                "found (saddle-point seed); show at least a 4 x 4 "
                "block of squares, reasonably sharp, not seen edge-on, or try seed='sb'"
            )
        lab0, p0, s0, diag["saddle_candidates"] = res
        grid.set(lab0, p0)
        diag["method"] = "saddle-point seed + lattice growth"
    else:
        lab0, p0, s0, region = _seed_sb_checked(
            gray, img_f, mask, pattern, scale, sb_flags, min_contrast, diag
        )
        grid.set(lab0, p0)
        diag["method"] = "findChessboardCornersSB seed + lattice check + growth"
    if grow or region is not None:
        _grow(grid, gray, img_f, s0, mask, min_contrast, region=None if grow else region)
    return _finish_chessboard(pattern, gray, img_f, grid, min_contrast, min_corners, diag)


def _seed_sb_checked(gray, img_f, mask, pattern, scale, sb_flags, min_contrast, diag):
    """SB seed with the lattice check (and sub-lattice repair). Returns labels, points, s0 and the
    SB hull (a region to fill when the SB labels had to be repaired, None when they were right)."""
    pts, labels, attempts = _seed_from_sb(gray, mask, pattern, scale, sb_flags)
    diag["sb_attempts"] = attempts
    if pts is None:
        raise DetectionError(
            f"no chessboard found by findChessboardCornersSB ({'; '.join(attempts) or 'image too small'}); "
            "show at least a 5 x 5 block of squares, reasonably sharp, not seen edge-on, or try seed='saddle'"
        )
    diag["sb_corners"] = int(len(pts))
    # SB corners are only seeds: re-refine them at full resolution with a window from their spacing
    ex, ey, _, _ = lattice_vectors(pts, labels)
    good = np.isfinite(ex).all(axis=1) & np.isfinite(ey).all(axis=1)
    sq = square_px(np.nan_to_num(ex, nan=1e3), np.nan_to_num(ey, nan=1e3))
    refined = subpix(gray, pts, np.maximum(_SUBPIX_FRACTION * np.where(good, sq, 10.0), 2.0))
    moved = np.linalg.norm(refined - pts, axis=1)
    pts = refined
    sc = lattice_scores(img_f, pts, labels, min_contrast)
    keep = sc["x_ok"] & points_inside(pts, gray.shape, mask, 2.0)
    keep &= good & (sq >= _MIN_SQUARE_PX) & (moved <= np.maximum(1.0, _MAX_SHIFT_FRACTION * sq))
    if (
        keep.sum() >= 4
        and sc["pol_ok"][keep].all()
        and len(sc["cell_corner"]) > 0
        and not sc["bad_cell"].any()
    ):
        diag["sb_labelling"] = "ok"
        shift = np.rint(np.median(labels[keep], axis=0)).astype(int)
        s0 = sc["s0"] * (1 - 2 * (int(shift.sum()) % 2))  # polarity reference for the shifted labels
        return labels[keep] - shift, pts[keep], s0, None
    diag["sb_labelling"] = "failed the lattice check: " + _lattice_reason(sc, keep)
    rep = _repair_seed(gray, img_f, pts, labels, mask, min_contrast)
    if rep is None:
        raise DetectionError(
            "findChessboardCornersSB returned a grid whose labelling fails the lattice check "
            f"({diag['sb_labelling']}) and no sub-lattice basis repaired it; the view may be too blurred, "
            "too oblique or too small; try a sharper, closer view, seed='saddle', or a ChArUco board"
        )
    lab0, p0, s0, coef = rep
    diag["sb_labelling"] += f"; repaired with basis {coef} (in units of the SB steps)"
    return lab0, p0, s0, cv2.convexHull(pts.astype(np.float32))


def _saddle_candidates(gray: np.ndarray, mask, scale: float, max_n: int = 4000) -> np.ndarray:
    """Saddle points (X-corner candidates), strongest first, (K, 2) full-resolution px.

    Response ``-(Ixx Iyy - Ixy^2)`` of the Gaussian-smoothed image (sigma 1.5 px at the working
    scale): positive at saddles, about 0 along edges, negative at blobs; 5 x 5 non-maximum suppression.
    """
    img = gray if scale == 1.0 else cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    f = cv2.GaussianBlur(img.astype(np.float32), (0, 0), 1.5)
    ixx = cv2.Sobel(f, cv2.CV_32F, 2, 0, ksize=3)
    iyy = cv2.Sobel(f, cv2.CV_32F, 0, 2, ksize=3)
    ixy = cv2.Sobel(f, cv2.CV_32F, 1, 1, ksize=3)
    resp = ixy * ixy - ixx * iyy
    peak = (resp == cv2.dilate(resp, np.ones((5, 5), np.uint8))) & (resp > 0)
    if not peak.any():
        return np.zeros((0, 2))
    thr = 0.05 * float(np.percentile(resp[peak], 99))
    ys, xs = np.nonzero(peak & (resp > thr))
    order = np.argsort(-resp[ys, xs])[:max_n]
    fx, fy = img.shape[1] / gray.shape[1], img.shape[0] / gray.shape[0]
    pts = np.column_stack([(xs[order] + 0.5) / fx - 0.5, (ys[order] + 0.5) / fy - 0.5])
    return pts[points_inside(pts, gray.shape, mask, 3.0)]


def _seed_saddle(gray, img_f, mask, scale, min_contrast, max_seeds: int = 25):
    """A verified 3 x 3 patch grown from saddle-point candidates: for candidates near the centre of
    the candidate cloud, try lattice bases made of vectors to nearby candidates (:func:`_test_patch`)."""
    from scipy.spatial import cKDTree

    cand = _saddle_candidates(gray, mask, scale)
    if len(cand) < 9:
        return None
    tree = cKDTree(cand)
    centre = np.median(cand, axis=0)
    order = np.argsort(np.linalg.norm(cand - centre, axis=1))[:max_seeds]
    _, nn = tree.query(cand[order], k=min(9, len(cand)))
    for k, neigh in zip(order, nn, strict=True):
        p0 = cand[k]
        vecs = cand[neigh[1:]] - p0
        for b1, b2 in _neighbour_bases(vecs, tree, p0):
            res = _test_patch(gray, img_f, p0, b1, b2, mask, min_contrast)
            if res is not None:
                lab, pts, s0 = res
                return lab, pts, s0, int(len(cand))
    return None


_MIN_SEED_SIDE_PX = 120  # the saddle seed's working image is never made smaller than this (short side)


def _seed_saddle_pyramid(gray, img_f, mask, scale, min_contrast, diag):
    """:func:`_seed_saddle` at ``scale``, then at half and a quarter of it while the working image keeps
    a short side of at least ``_MIN_SEED_SIDE_PX``: the candidates' 1.5 px Hessian and their nearest
    neighbours suit squares of about 8-40 working px, so large squares (a close 5 x 4 board: 87 px at
    720 x 576) are found one or two octaves down. Every corner is refined at full resolution later."""
    s = scale
    while True:
        res = _seed_saddle(gray, img_f, mask, s, min_contrast)
        if res is not None:
            diag["saddle_scale"] = s
            return res
        s /= 2
        if min(gray.shape) * s < _MIN_SEED_SIDE_PX:
            return None


def _neighbour_bases(vecs: np.ndarray, tree, p0: np.ndarray):
    """Plausible square-lattice bases from vectors to nearby candidates: pairs 35-145 deg apart with
    length ratio <= 2.5 whose negatives also land near candidates (an X-corner has 4 edge neighbours)."""
    out = []
    norms = np.linalg.norm(vecs, axis=1)
    ok = norms > 4.0
    vecs, norms = vecs[ok], norms[ok]
    back = tree.query(p0 - vecs)[0] < 0.3 * norms  # the opposite neighbour exists
    for i in range(len(vecs)):
        if not back[i]:
            continue
        for j in range(i + 1, len(vecs)):
            if not back[j]:
                continue
            cos = vecs[i] @ vecs[j] / (norms[i] * norms[j])
            if abs(cos) > 0.82 or max(norms[i], norms[j]) > 2.5 * min(norms[i], norms[j]):
                continue
            b1, b2 = vecs[i], vecs[j]
            if b1[0] * b2[1] - b1[1] * b2[0] < 0:
                b2 = -b2
            out.append((norms[i] + norms[j], b1, b2))
    out.sort(key=lambda t: t[0])
    return [(b1, b2) for _, b1, b2 in out[:6]]


def _lattice_reason(sc, keep) -> str:
    parts = []
    n_pol = int((~sc["pol_ok"][keep]).sum())
    if n_pol:
        parts.append(f"{n_pol} corners with the wrong polarity")
    if sc["bad_cell"].any():
        parts.append(f"{int(sc['bad_cell'].sum())} of {len(sc['bad_cell'])} cells not uniform")
    if not parts:
        parts.append("too few verifiable corners")
    return ", ".join(parts)


def _finish_chessboard(
    pattern, gray, img_f, grid, min_contrast, min_corners, diag, tolerant=False, mask=None
) -> Detection:
    labels, pts = grid.labels_points()
    if len(pts) < 4:
        raise DetectionError(f"only {len(pts)} verified chessboard corners; need >= {min_corners}")
    # final whole-grid check; drop the corners of any bad cell, refuse if the labelling is systematically off
    sc = lattice_scores(img_f, pts, labels, min_contrast, tolerant)
    bad_cells = sc["cell_corner"][sc["bad_cell"]]
    n_cells = len(sc["cell_corner"])
    if len(bad_cells) > max(2, 0.02 * n_cells):
        raise DetectionError(
            f"{len(bad_cells)} of {n_cells} cells of the grown "
            "chessboard grid are not uniform squares: the corner "
            "labelling is not trustworthy (occlusions, highlights or a non-chessboard texture?)"
        )
    drop = np.zeros(len(pts), bool)
    if len(bad_cells):
        idx, lo = index_grid(labels)
        for k in bad_cells:
            c, r = labels[k] - lo + 1
            for dc, dr in ((0, 0), (1, 0), (0, 1), (1, 1)):
                drop[idx[r + dr, c + dc]] = True
    drop |= ~sc["x_ok"] | ~sc["pol_ok"]
    drop |= square_px(np.nan_to_num(sc["ex"]), np.nan_to_num(sc["ey"])) < _MIN_SQUARE_PX
    labels, pts = labels[~drop], pts[~drop]
    pol = sc["s0"] * (1 - 2 * ((labels[:, 0] + labels[:, 1]) % 2))
    if len(pts) < min_corners:
        raise DetectionError(
            f"only {len(pts)} verified chessboard corners; need >= {min_corners}"
            + (
                ": show more of the board (a board larger than the view shows few corners), sharper, "
                "or lower min_corners"
                if tolerant
                else ""
            )
        )
    if tolerant:
        _refuse_a_whole_smaller_board(pattern, img_f, pts, labels, sc["s0"], mask)
    # orientation: board x right, y down must map to a positively oriented image frame (front view)
    ex, ey = (sc["ex"], sc["ey"]) if not drop.any() else lattice_vectors(pts, labels)[:2]
    det = ex[:, 0] * ey[:, 1] - ex[:, 1] * ey[:, 0]
    if np.median(det[np.isfinite(det)]) < 0:
        labels = labels * np.array([-1, 1])
        pol = -pol  # mirroring the columns swaps the diagonal pairs
        ex = -ex
    vx, vy = ex[:, 1][np.isfinite(ex[:, 1])], ey[:, 1][np.isfinite(ey[:, 1])]
    down = np.array([np.median(vx), np.median(vy)]) if len(vx) and len(vy) else None
    placed = _place_on_board(labels, pol, pattern.inner_cols, pattern.inner_rows, down)
    if placed is None:
        ext = sorted(labels.max(axis=0) - labels.min(axis=0) + 1, reverse=True)
        raise DetectionError(
            f"found a verified {ext[0]} x {ext[1]} corner grid, "
            f"which does not fit a board of {pattern.inner_cols} x "
            f"{pattern.inner_rows} inner corners; check inner_cols/inner_rows (inner corners per row and "
            "column, OpenCV's patternSize)"
        )
    board_lab, absolute, n_place = placed
    ids = board_lab[:, 1] * pattern.inner_cols + board_lab[:, 0]
    diag.update(
        n_cells=int(n_cells),
        n_rejected_cells=int(len(bad_cells)),
        n_dropped_corners=int(drop.sum()),
        n_placements=int(n_place),
        min_contrast_dn=float(min_contrast),
    )
    return make_detection(
        pattern, ids, pts, gray.shape, absolute_ids=absolute, grid_indices=board_lab, diagnostics=diag
    )


# ----------------------------------------------------------------------------------------------------
# the one-pass detector: saddle points, their edge links, labels, full-resolution refinement
# ----------------------------------------------------------------------------------------------------


_MIN_GRAPH_SIDE_PX = 120  # the graph's working image is never made smaller than this (short side)


def detect_chessboard_graph(
    pattern: Chessboard, gray, mask, min_corners: int, scale=None, grow: bool = True
) -> Detection:
    """Detect ``pattern`` from the labelled graph of saddle points (:mod:`.corner_graph`): refine every
    labelled corner at full resolution, check it photometrically (the test tolerant of real cameras),
    grow over corners the graph missed (within the board's size), and check and place the whole grid.

    ``scale``: the working scale of the saddle points (default
    :func:`~endolab.patterns.corner_graph.working_scale`); ``grow=False`` returns the graph's verified
    corners only. Where nothing is found there, the graph is
    built again an octave down (and again, while the working image keeps a short side of
    :data:`_MIN_GRAPH_SIDE_PX`): very large squares give saddle responses along their edges at the
    first scale (a close 5 x 4 board: 87 px squares at 720 x 576).
    """
    min_contrast = max(MIN_CONTRAST_DN, 0.15 * histogram_contrast(gray, mask))
    s = working_scale(gray.shape) if scale is None else scale
    while True:
        try:
            return _graph_detection(pattern, gray, mask, min_corners, s, min_contrast, grow)
        except DetectionError:
            s /= 2
            if min(gray.shape) * s < _MIN_GRAPH_SIDE_PX:
                raise


def _graph_detection(pattern, gray, mask, min_corners, s, min_contrast, grow) -> Detection:
    n_max = max(150, int(2.5 * pattern.n_points) + 30)
    pts, theta, resp = saddle_points(gray, mask, s, n_max)
    idx, labels = label_grid(edge_links(pts, theta), resp)
    diag: dict[str, Any] = {
        "seed": "graph",
        "method": "saddle-point graph + lattice check (+ growth)",
        "working_scale": s,
        "saddle_candidates": int(len(pts)),
        "graph_corners": int(len(idx)),
    }
    if len(idx) < 9:
        raise DetectionError(
            f"no chessboard grid among the image's {len(pts)} saddle points (the largest linked grid has "
            f"{len(idx)} corners); show at least a 3 x 3 block of inner corners, reasonably sharp and not "
            "seen edge-on"
        )
    p, labels, s0 = _verified_graph_corners(gray, pts[idx], labels, mask, min_contrast)
    diag["verified_graph_corners"] = int(len(p))
    if len(p) < 4:
        raise DetectionError(
            f"the saddle-point grid ({len(idx)} corners) failed the lattice check: no 2 x 2 block of "
            "verified corners; the view may be too blurred, too oblique or too small"
        )
    lo = labels.min(axis=0)
    grid = _Grid(max(pattern.inner_cols, pattern.inner_rows) + int(np.ptp(labels, axis=0).max()))
    grid.set(labels - lo, p)
    s0 *= 1 - 2 * (int(lo.sum()) % 2)  # the polarity reference of the shifted labels
    ext = np.ptp(labels, axis=0) + 1
    board = (pattern.inner_cols, pattern.inner_rows)
    complete = len(p) == pattern.n_points and sorted(ext) == sorted(board)
    if grow and not complete:
        _grow(grid, gray, gray, s0, mask, min_contrast, tolerant=True, limit=board)
    diag["grown"] = grow and not complete
    diag["open_side_windows_widened"] = _widen_open_side_windows(gray, grid)
    return _finish_chessboard(
        pattern, gray, gray, grid, min_contrast, min_corners, diag, tolerant=True, mask=mask
    )


def _verified_graph_corners(gray, pts, labels, mask, min_contrast):
    """The graph's corners that pass the tolerant X-junction and polarity test after ``cornerSubPix``
    (half-window 0.3 of the local square, 0.2 at a corner with an open side, whose border square a
    paper's edge may cut to 0.3; a move of at most a quarter square): points, labels and the polarity
    reference ``s0`` (polarity ``s0 (-1)^(c + r)``).

    Lattice vectors come from the labelled neighbours, except that a neighbour much nearer than the one
    opposite is ignored (the side is then open): the junctions where a paper's edge cuts the border
    squares are linked to the grid, a fraction of a square beyond its outermost corners.
    """
    ex, ey, sides = _robust_lattice_vectors(pts, labels)
    good = np.isfinite(ex).all(axis=1) & np.isfinite(ey).all(axis=1)
    ex, ey = np.nan_to_num(ex, nan=1e3), np.nan_to_num(ey, nan=1e3)
    sq = square_px(ex, ey)
    hw = np.maximum(np.where(sides.any(axis=1), _OPEN_SUBPIX_FRACTION, _SUBPIX_FRACTION) * sq, 2.0)
    good &= (sq >= _MIN_SQUARE_PX) & neighbourhood_inside(pts, ex, ey, gray.shape, mask, hw, sides)
    sel = np.flatnonzero(good)
    p = subpix(gray, pts[sel], hw[sel])
    ok = np.linalg.norm(p - pts[sel], axis=1) <= np.maximum(1.0, _MAX_SHIFT_FRACTION * sq[sel])
    sel, p = sel[ok], p[ok]
    if len(sel) == 0:
        return p, labels[sel], 1
    score, pol, contrast, _ = x_junction(gray, p, ex[sel], ey[sel], sides[sel])
    x_ok = (score >= X_SCORE_MIN) & (contrast >= min_contrast)
    s = pol * (1 - 2 * ((labels[sel, 0] + labels[sel, 1]) % 2))
    s0 = 1 if np.sum(s[x_ok] > 0) >= np.sum(s[x_ok] < 0) else -1
    keep = x_ok & (s == s0)
    return p[keep], labels[sel[keep]], s0


_MAX_WIDENED_MOVE_PX = 0.5  # the move of a corner re-refined with the full window, at most (px and ...)
_MAX_WIDENED_MOVE_FRACTION = 0.02  # ... this fraction of a square)


def _widen_open_side_windows(gray, grid: _Grid) -> int:
    """Re-refine the grid's corners with an open side with the full half-window (0.3 of a square; they
    were found with 0.15, which a border square cut to 0.3 or the scope's rim cannot reach) and keep the
    new position where it moved at most ``min(0.5 px, 0.02 square)`` from the old one: something else in
    the wider window (the paper's edge, the rim) pulls a corner farther. Updates ``grid`` in place;
    returns the number of corners moved."""
    labels, pts = grid.labels_points()
    if len(pts) < 4:
        return 0
    ex, ey, idx, lo = lattice_vectors(pts, labels)
    sel = np.flatnonzero(open_sides(labels, idx, lo).any(axis=1))
    if len(sel) == 0:
        return 0
    sq = square_px(np.nan_to_num(ex[sel], nan=1e3), np.nan_to_num(ey[sel], nan=1e3))
    wide = subpix(gray, pts[sel], np.maximum(_SUBPIX_FRACTION * sq, 2.0))
    ok = np.linalg.norm(wide - pts[sel], axis=1) <= np.minimum(
        _MAX_WIDENED_MOVE_PX, _MAX_WIDENED_MOVE_FRACTION * sq
    )
    ok &= points_inside(wide, gray.shape, None, np.maximum(_SUBPIX_FRACTION * sq, 2.0) + 2)
    sel = sel[ok]
    grid.P[labels[sel, 1] + grid.off, labels[sel, 0] + grid.off] = wide[ok]
    return int(len(sel))


def _robust_lattice_vectors(pts, labels, max_ratio: float = 1.5):
    """Per-corner lattice vectors ``ex``, ``ey`` (M, 2) px and open sides (M, 4) (+c, -c, +r, -r): a
    central difference where both neighbours are within ``max_ratio`` of each other's distance, else the
    one-sided difference to the farther one (the nearer is not a lattice neighbour) or to the only one."""
    idx, lo = index_grid(labels)
    rr, cc = labels[:, 1] - lo[1] + 1, labels[:, 0] - lo[0] + 1
    out, sides = [], []
    for dr, dc in ((0, 1), (1, 0)):
        fwd, bwd = idx[rr + dr, cc + dc], idx[rr - dr, cc - dc]
        vf = np.where((fwd >= 0)[:, None], pts[np.maximum(fwd, 0)] - pts, np.nan)
        vb = np.where((bwd >= 0)[:, None], pts - pts[np.maximum(bwd, 0)], np.nan)
        nf, nb = np.linalg.norm(vf, axis=1), np.linalg.norm(vb, axis=1)
        with np.errstate(invalid="ignore"):
            use_f = (fwd >= 0) & ~(nf * max_ratio < nb)
            use_b = (bwd >= 0) & ~(nb * max_ratio < nf)
        v = np.where((use_f & use_b)[:, None], (vf + vb) / 2, np.where(use_f[:, None], vf, vb))
        v[~(use_f | use_b)] = np.nan
        out.append(v)
        sides += [~use_f, ~use_b]
    return out[0], out[1], np.column_stack(sides)


def _refuse_a_whole_smaller_board(pattern, img, pts, labels, s0: int, mask) -> None:
    """Raise when the verified grid is a whole board smaller than ``pattern`` (wrong ``inner_cols`` /
    ``inner_rows``): a full rectangle of corners whose every side ends inside the image (the next row
    out lies in the image and mask, and no corner was found there) beyond a row of squares of the
    colours the lattice predicts (the border squares)."""
    lo, hi = labels.min(axis=0), labels.max(axis=0)
    ext = hi - lo + 1
    board = (pattern.inner_cols, pattern.inner_rows)
    if len(pts) != ext[0] * ext[1] or sorted(ext) == sorted(board):
        return
    grid = np.full((ext[1], ext[0], 2), np.nan)
    grid[labels[:, 1] - lo[1], labels[:, 0] - lo[0]] = pts
    if min(ext) < 2:
        return
    # (corners from the outermost line in, the line of the squares' (-c, -r) corners, first index, columns?)
    sides = [(grid, lo[1] - 1, lo[0], False), (grid[::-1], hi[1], lo[0], False)]  # -r, +r
    t = grid.transpose(1, 0, 2)
    sides += [(t, lo[0] - 1, lo[1], True), (t[::-1], hi[0], lo[1], True)]  # -c, +c
    for g, line, first, swapped in sides:
        edge, inner = g[0], g[1]  # the outermost line of corners and the next one in
        out = 2 * edge - inner  # where the next line out would be
        sq = np.linalg.norm(edge - inner, axis=1)
        if not points_inside(out, img.shape, mask, 0.5 * np.median(sq)).all():
            return  # the board may go on out of view
        # the squares between the outermost line and the next one out: colours as the lattice predicts
        mid = (edge[:-1] + edge[1:]) / 2 + 0.15 * (edge[:-1] - inner[:-1])
        k = first + np.arange(len(mid))
        c, r = (np.full_like(k, line), k) if swapped else (k, np.full_like(k, line))
        bright = s0 * (1 - 2 * ((c + r) % 2)) > 0  # the (+c, +r) square of corner (c, r)
        v = bilinear(img, mid)
        level = (v.max() + v.min()) / 2
        if np.mean((v > level) == bright) < 0.8 or v.max() - v.min() < MIN_CONTRAST_DN:
            return
    raise DetectionError(
        f"the whole board is in view and has {max(ext)} x {min(ext)} inner corners, not "
        f"{pattern.inner_cols} x {pattern.inner_rows}: pass Chessboard({max(ext)}, {min(ext)}, ...) "
        "(inner corners per row and column, OpenCV's patternSize)"
    )
