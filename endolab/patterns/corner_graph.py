"""Chessboard corners in one pass: saddle points, each with its bright and dark diagonal, linked to their
four edge neighbours and labelled by walking the links.

At an X-corner the smoothed image is locally ``k (n1 . x)(n2 . x)`` (``n1``, ``n2`` the normals of its two
edges), so the Hessian's eigenvector of positive curvature points along the diagonal through the two
bright squares and the other along the dark diagonal. A corner's four edge neighbours lie one in each
quadrant between those diagonals, and have the opposite polarity (their bright diagonal is the corner's
dark one, within the perspective's drift); its diagonal neighbours have the same polarity and are not
linked. A link is kept when each end is the other's nearest opposite-polarity candidate in that
quadrant. Walking the links from corner to corner gives every corner of the connected grid a lattice
label (column, row) relative to the first: no seed search, a few numpy calls and one pass over the
corners. The labels are only a proposal: :func:`~endolab.patterns.chessboard_detect.detect_chessboard`
refines every corner at full resolution and checks the labelling photometrically before anything is
returned.
"""

from __future__ import annotations

import math
import threading

import cv2
import numpy as np

_MIN_RESPONSE = 1e-3  # least saddle response, (grey levels / px^2)^2
_SIGMA_PX = 1.5  # Gaussian smoothing of the working image before the Hessian, working px
_MAX_LINK_RATIO = 2.5  # a link at most this many times the corner's second shortest one


def working_scale(shape: tuple[int, int], short_side_px: int = 240) -> float:
    """The largest power of 1/2 (at most 1/2, or 1 for small images) that keeps the image's short side at
    least ``short_side_px`` (a 640 x 480 image: 1/2; 1920 x 1080: 1/4)."""
    s = 1.0
    while min(shape) * s / 2 >= short_side_px:
        s /= 2
    return s


_SCRATCH = threading.local()


def scratch(name: str, shape: tuple, dtype=np.float32) -> np.ndarray:
    """A per-thread work array, reused from call to call (its contents are garbage).

    A fresh array of a few hundred kB comes from new pages of memory, and touching them costs more
    than the filter that fills them (about 270 page faults, 0.4 ms, for the saddle response of a
    640 x 480 image); reusing the arrays of the last call costs none.
    """
    bufs = _SCRATCH.__dict__.setdefault("bufs", {})
    b = bufs.get(name)
    if b is None or b.shape != tuple(shape) or b.dtype != dtype:
        b = bufs[name] = np.empty(shape, dtype)
    return b


def _dog_kernels(sigma: float):
    """Sampled Gaussian (7 taps for sigma 1.5) and its first and second derivatives, each normalised to
    respond exactly to ``x`` and ``x^2 / 2``."""
    r = int(math.ceil(2 * sigma))
    x = np.arange(-r, r + 1, dtype=np.float64)
    g0 = np.exp(-(x**2) / (2 * sigma**2))
    g0 /= g0.sum()
    g1 = -x * g0
    g1 /= -(g1 * x).sum()
    g2 = (x**2 / sigma**2 - 1.0) * g0
    g2 -= g2.mean()
    g2 /= (g2 * x**2).sum() / 2
    return tuple(np.asarray(k, np.float32) for k in (g0, g1, g2))


_G0, _G1, _G2 = _dog_kernels(_SIGMA_PX)


def saddle_points(gray: np.ndarray, mask: np.ndarray | None, scale: float, max_n: int):
    """X-corner candidates, strongest first: positions (K, 2) in full-resolution px (sub-pixel peak of the
    response), the angle (K,) of each one's bright diagonal (rad, image axes) and the response (K,).

    The response is ``Ixy^2 - Ixx Iyy`` of the image scaled by ``scale``, the second derivatives taken
    with derivative-of-Gaussian filters of sigma :data:`_SIGMA_PX` (positive at saddles), local maxima in
    5 x 5, above 5 % of the 99th percentile.
    """
    img = gray if scale == 1.0 else cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    ixx = cv2.sepFilter2D(img, cv2.CV_32F, _G2, _G0, dst=scratch("ixx", img.shape))
    iyy = cv2.sepFilter2D(img, cv2.CV_32F, _G0, _G2, dst=scratch("iyy", img.shape))
    ixy = cv2.sepFilter2D(img, cv2.CV_32F, _G1, _G1, dst=scratch("ixy", img.shape))
    resp = np.multiply(ixy, ixy, out=scratch("resp", img.shape))
    resp -= np.multiply(ixx, iyy, out=scratch("tmp", img.shape))
    resp[:2, :] = resp[-2:, :] = resp[:, :2] = resp[:, -2:] = 0.0  # no peak on the border (quadratic fit)
    dil = cv2.dilate(resp, None, dst=scratch("tmp", img.shape), iterations=2)  # 3 x 3 twice: 5 x 5
    peak = cv2.compare(resp, dil, cv2.CMP_GE, dst=scratch("peak", img.shape, np.uint8))
    # above float noise (an X of 1 grey level's contrast responds about 5e-3): a blank image has no peak
    peak &= cv2.compare(resp, _MIN_RESPONSE, cv2.CMP_GT, dst=scratch("pos", img.shape, np.uint8))
    nz = cv2.findNonZero(peak)
    if nz is None:
        return np.zeros((0, 2)), np.zeros(0), np.zeros(0)
    nz = nz.reshape(-1, 2)  # (N, 1, 2) on OpenCV 4, (N, 2) on 5
    xs, ys = nz[:, 0], nz[:, 1]
    r = resp[ys, xs]
    keep = r > 0.05 * float(np.partition(r, int(0.99 * (len(r) - 1)))[int(0.99 * (len(r) - 1))])
    xs, ys, r = xs[keep], ys[keep], r[keep]
    if len(r) > max_n:
        top = np.argpartition(-r, max_n)[:max_n]
        xs, ys, r = xs[top], ys[top], r[top]
    order = np.argsort(-r)
    xs, ys, r = xs[order], ys[order], r[order]
    # sub-pixel peak: a parabola through the response on each axis
    dx = _parabola_peak(resp[ys, xs - 1], r, resp[ys, xs + 1])
    dy = _parabola_peak(resp[ys - 1, xs], r, resp[ys + 1, xs])
    theta = 0.5 * np.arctan2(2.0 * ixy[ys, xs], ixx[ys, xs] - iyy[ys, xs])  # eigenvector of max curvature
    fx, fy = img.shape[1] / gray.shape[1], img.shape[0] / gray.shape[0]
    pts = np.column_stack([(xs + dx + 0.5) / fx - 0.5, (ys + dy + 0.5) / fy - 0.5])
    # a corner on a pixel boundary of a noise-free image ties 2 or 4 pixels: one candidate each
    _, first = np.unique(
        np.rint(np.column_stack([xs + dx, ys + dy]) * 2).astype(np.int64), axis=0, return_index=True
    )
    if len(first) < len(pts):
        first.sort()
        pts, theta, r = pts[first], theta[first], r[first]
    if mask is not None:
        ij = np.clip(np.rint(pts).astype(int), 0, [gray.shape[1] - 1, gray.shape[0] - 1])
        inside = mask[ij[:, 1], ij[:, 0]]
        pts, theta, r = pts[inside], theta[inside], r[inside]
    return pts, theta.astype(np.float64), r.astype(np.float64)


def _parabola_peak(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    den = a - 2.0 * b + c
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.where(den < 0, 0.5 * (a - c) / den, 0.0)
    return np.clip(d, -0.5, 0.5)


def edge_links(pts: np.ndarray, theta: np.ndarray, k: int = 8) -> np.ndarray:
    """(K, 4) index of each candidate's edge neighbour in the quadrants (+a, +b), (-a, +b), (-a, -b),
    (+a, -b) of its bright (a) and dark (b) diagonals, -1 where there is none; links are mutual."""
    from scipy.spatial import cKDTree

    n = len(pts)
    links = -np.ones((n, 4), np.int64)
    if n < 5:
        return links
    kk = min(k, n - 1)
    dist, nn = cKDTree(pts, balanced_tree=False, compact_nodes=False).query(pts, k=kk + 1)
    dist, nn = dist[:, 1:], nn[:, 1:]
    vx, vy = pts[nn, 0] - pts[:, 0, None], pts[nn, 1] - pts[:, 1, None]
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    a = vx * c + vy * s
    b = vy * c - vx * s
    quad = 2 * (b < 0) + ((a < 0) ^ (b < 0))  # 0: (+a, +b), 1: (-a, +b), 2: (-a, -b), 3: (+a, -b)
    c2, s2 = np.cos(2 * theta), np.sin(2 * theta)
    opposite = c2[:, None] * c2[nn] + s2[:, None] * s2[nn] < 0  # the bright diagonal turned by > 45 deg
    key = np.where(opposite & (dist > 2.0), quad, 4)
    rows = np.arange(n)
    for q in range(4):
        hit = key == q
        first = np.argmax(hit, axis=1)
        has = hit[rows, first]
        links[has, q] = nn[has, first[has]]
    # a link is kept when the neighbour links back, and when it is not much longer than the corner's others
    _keep_mutual(links)
    safe = np.maximum(links, 0)
    length = np.hypot(pts[safe, 0] - pts[:, 0, None], pts[safe, 1] - pts[:, 1, None])
    length[links < 0] = np.inf
    # the second shortest link (the shortest where there is one): one short link to a junction a
    # fraction of a square away (a narrow border square) does not set the scale
    srt = np.sort(length, axis=1)
    typical = np.where(np.isfinite(srt[:, 1]), srt[:, 1], srt[:, 0])[:, None]
    links[length > _MAX_LINK_RATIO * typical] = -1
    _keep_mutual(links)
    return links


def _keep_mutual(links: np.ndarray) -> None:
    """Remove, in place, every link whose other end does not link back."""
    back = (links[np.maximum(links, 0)] == np.arange(len(links))[:, None, None]).any(axis=2)
    links[~back] = -1


_ROT = np.array([[[1, 0], [0, 1]], [[0, -1], [1, 0]], [[-1, 0], [0, -1]], [[0, 1], [-1, 0]]])  # R^k
_STEP = _ROT[:, :, 0]  # the lattice step of a link in quadrant q, in its corner's frame: R^q (1, 0)


def label_grid(links: np.ndarray, response: np.ndarray, min_size: int = 9):
    """Lattice labels of a linked grid: ``(index (M,), labels (M, 2))``, labels (column, row) relative to
    its root; corners with a link that disagrees with their label, or sharing a label, are left out.

    A link from corner ``i`` in its quadrant ``q`` is the lattice step ``R^q (1, 0)`` in ``i``'s frame
    (the quadrants turn by 90 deg each), and the neighbour ``j``'s frame is ``i``'s turned by
    ``k = q - q' + 2`` quarter turns (``q'`` the quadrant of the link back from ``j``; odd, since the
    polarity alternates; even turns are not links). Labels and frames are composed along a breadth-first
    spanning tree (by pointer jumping, in numpy) from the strongest corner with the most links; every
    other link is then checked. Roots are tried in that order until a grid of ``min_size`` corners is
    found (at most five).
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import breadth_first_order

    n = len(links)
    empty = np.zeros(0, np.int64), np.zeros((0, 2), np.int64)
    rows = np.arange(n)[:, None]
    safe = np.maximum(links, 0)
    back = np.argmax(links[safe] == rows[:, :, None], axis=2)  # q' of every link (links are mutual)
    turn = (np.arange(4)[None, :] - back + 2) % 4
    links = np.where((links >= 0) & (turn % 2 == 1), links, -1)
    has = links >= 0
    degree = has.sum(axis=1)
    if degree.sum() < 8:
        return empty
    graph = csr_matrix(
        (np.ones(int(degree.sum())), links[has], np.concatenate([[0], np.cumsum(degree)])), shape=(n, n)
    )
    tried = np.zeros(n, bool)
    order = np.zeros(0, np.int64)
    pred = np.zeros(0, np.int64)
    for root in np.lexsort((-response, -degree))[:5]:
        if tried[root] or degree[root] < 2:
            continue
        order, pred = breadth_first_order(graph, int(root), directed=True, return_predecessors=True)
        tried[order] = True
        if len(order) >= min_size:
            break
    if len(order) < min_size:
        return empty
    kids = order[1:]
    par = pred[kids]
    q_par = np.argmax(links[par] == kids[:, None], axis=1)
    # each node's transform relative to its parent: frame turn K and label offset t (in the parent's frame)
    parent = np.full(n, -1, np.int64)
    K = np.zeros(n, np.int64)
    t = np.zeros((n, 2), np.int64)
    parent[kids] = par
    K[kids] = turn[par, q_par]
    t[kids] = _STEP[q_par]
    _compose_to_root(parent, K, t, order)
    # every link inside the grid must agree: label(j) - label(i) = R^K(i) step(q)
    inside = np.zeros(n, bool)
    inside[order] = True
    i, q = np.nonzero(has & inside[:, None])
    j = links[i, q]
    sel = inside[j]
    i, q, j = i[sel], q[sel], j[sel]
    bad_link = (t[j] - t[i] != np.einsum("mab,mb->ma", _ROT[K[i]], _STEP[q])).any(axis=1)
    bad = np.zeros(n, bool)
    bad[i[bad_link]] = bad[j[bad_link]] = True
    idx = order[~bad[order]]
    lab = t[idx]
    # two corners with one label: neither is trusted
    key = (lab[:, 0] - lab[:, 0].min()) * (int(np.ptp(lab[:, 1])) + 1) + (lab[:, 1] - lab[:, 1].min())
    cnt = np.bincount(key)
    keep = cnt[key] == 1
    return idx[keep], lab[keep]


def _compose_to_root(parent: np.ndarray, K: np.ndarray, t: np.ndarray, order: np.ndarray) -> None:
    """Pointer jumping: replace every node's (turn, offset) relative to its parent by the one relative to
    the root, in place: ``(K, t) <- (K_p + K, t_p + R^K_p t)``, ``p <- parent(p)``, until every chain ends."""
    nodes = order[1:]
    p = parent.copy()
    while True:
        act = nodes[p[nodes] >= 0]
        if len(act) == 0:
            return
        pa = p[act]
        t[act] = t[pa] + np.einsum("mab,mb->ma", _ROT[K[pa]], t[act])
        K[act] = (K[pa] + K[act]) % 4
        p[act] = p[pa]
