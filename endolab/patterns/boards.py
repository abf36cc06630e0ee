"""The calibration patterns: exact geometry, textures and printable files; ``detect`` runs the detector
of each pattern (:mod:`.chessboard_detect`, :mod:`.charuco_detect`, :mod:`.dot_detect`).

The ``grid`` frame, the point ids and the rendering are described in :mod:`endolab.patterns`.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np
from scipy import sparse

from .._validate import check_positive
from ..errors import InputError
from .charuco_detect import HAS_CHECK_MARKERS, detect_charuco
from .chessboard_detect import detect_chessboard, detect_chessboard_graph
from .detection import WHITE, Detection, as_gray, check_int, read_only, resolve_mask
from .dot_detect import detect_dotgrid, detect_single_dot
from .printable import annotate_png, caption_lines, pdf_bytes, png_bytes, strip_mm

# ----------------------------------------------------------------------------------------------------
# exact rasterisation
# ----------------------------------------------------------------------------------------------------


def _coverage_matrix(edges_px: np.ndarray, n_px: int) -> sparse.csr_matrix:
    """Overlap (in pixel units) of pixel ``j`` (covering ``[j, j+1)``) with cell ``k`` (``[e_k, e_k+1)``).

    Returns a sparse (n_px, K) matrix; rows sum to the covered fraction of each pixel.
    """
    e = np.clip(np.asarray(edges_px, dtype=np.float64), 0.0, float(n_px))
    lo, hi = e[:-1], e[1:]
    first = np.floor(lo).astype(np.int64)
    last = np.minimum(np.ceil(hi).astype(np.int64), n_px) - 1
    counts = np.maximum(last - first + 1, 0)
    cell = np.repeat(np.arange(len(lo)), counts)
    offsets = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    pix = np.repeat(first, counts) + offsets
    overlap = np.minimum(pix + 1, hi[cell]) - np.maximum(pix, lo[cell])
    keep = overlap > 0
    return sparse.csr_matrix((overlap[keep], (pix[keep], cell[keep])), shape=(n_px, len(lo)))


def _raster_cells(x_edges_mm, y_edges_mm, values, px_per_mm: float, size_px: tuple[int, int]) -> np.ndarray:
    """Exact box-filtered image of a piecewise-constant pattern on an axis-aligned cell grid.

    ``values[i, j]`` (0 = black, 1 = white) fills ``[x_j, x_j+1) x [y_i, y_i+1)`` (texture mm, from
    the image's top-left edge). Pixels outside the cells are white. Returns float64 in [0, 1].
    """
    w, h = size_px
    wx = _coverage_matrix(np.asarray(x_edges_mm) * px_per_mm, w)
    wy = _coverage_matrix(np.asarray(y_edges_mm) * px_per_mm, h)
    blackness = 1.0 - np.asarray(values, dtype=np.float64)
    img = wy @ (wx @ blackness.T).T  # (h, ny) @ (ny, w): exact pixel-area average of the blackness
    return 1.0 - np.asarray(img, dtype=np.float32)


def _raster_discs(
    centres_mm: np.ndarray, radius_mm: float, px_per_mm: float, size_px: tuple[int, int], supersample: int = 4
) -> np.ndarray:
    """Black discs on white; each pixel's black fraction from ``supersample^2`` samples with an
    analytic linear edge ramp (error far below 1e-3 of a pixel's area). Returns float64 in [0, 1]."""
    w, h = size_px
    img = np.ones((h, w))
    r_px = radius_mm * px_per_mm
    ss = supersample
    sub = (np.arange(ss) + 0.5) / ss
    for cx_mm, cy_mm in np.asarray(centres_mm, dtype=np.float64):
        cx, cy = cx_mm * px_per_mm, cy_mm * px_per_mm  # pixel-edge coordinates
        x0, x1 = max(int(np.floor(cx - r_px)) - 1, 0), min(int(np.ceil(cx + r_px)) + 1, w)
        y0, y1 = max(int(np.floor(cy - r_px)) - 1, 0), min(int(np.ceil(cy + r_px)) + 1, h)
        if x0 >= x1 or y0 >= y1:
            continue
        xs = (np.arange(x0, x1)[:, None] + sub[None, :]).ravel()
        ys = (np.arange(y0, y1)[:, None] + sub[None, :]).ravel()
        d = np.hypot(xs[None, :] - cx, ys[:, None] - cy)
        black = np.clip((r_px - d) * ss + 0.5, 0.0, 1.0)  # sub-sample coverage, edge ramp 1 sub-pixel wide
        black = black.reshape(y1 - y0, ss, x1 - x0, ss).mean(axis=(1, 3))
        img[y0:y1, x0:x1] -= black
    return np.clip(img, 0.0, 1.0)


def _to_uint8(img01: np.ndarray) -> np.ndarray:
    scaled = cv2.multiply(np.asarray(img01, dtype=np.float32), float(WHITE))
    return np.clip(np.rint(scaled), 0, WHITE).astype(np.uint8)


def _size_px(size_mm: tuple[float, float], px_per_mm: float) -> tuple[int, int]:
    return (int(math.ceil(size_mm[0] * px_per_mm - 1e-9)), int(math.ceil(size_mm[1] * px_per_mm - 1e-9)))


# ----------------------------------------------------------------------------------------------------
# pattern base class
# ----------------------------------------------------------------------------------------------------


class _Pattern:
    """Behaviour shared by all patterns (geometry comes from the subclass)."""

    # subclasses provide: _content_mm (w, h of the printed content without margin), _origin_mm (grid
    # origin measured from the content's top-left edge), points_grid, ids, _raster(ppm, size_px, offset)

    @property
    def size_mm(self) -> tuple[float, float]:
        """``(width, height)`` of the printed pattern including the white margin, mm."""
        w, h = self._content_mm
        return (w + 2 * self.margin_mm, h + 2 * self.margin_mm)

    @property
    def n_points(self) -> int:
        """Number of points ``N`` of the pattern."""
        return int(len(self.ids))

    def _texture_offset_mm(self, margin_mm: float) -> tuple[float, float]:
        ox, oy = self._origin_mm
        return (margin_mm + ox, margin_mm + oy)

    def render(self, px_per_mm: float, margin_mm: float | None = None) -> np.ndarray:
        """Rasterise the pattern, exactly (pixel-area-accurate), white = 255, black = 0.

        Parameters
        ----------
        px_per_mm : float
            Resolution, px per mm (``dpi / 25.4`` for printing).
        margin_mm : float, optional
            White margin on every side, mm; the pattern's ``margin_mm`` by default.

        Returns
        -------
        numpy.ndarray, shape (H, W), uint8
            ``W = ceil(width_mm * px_per_mm)``, ``H = ceil(height_mm * px_per_mm)``; texture pixel
            ``j`` covers ``[j, j + 1) / px_per_mm`` mm from the image's left edge.
        """
        img, _ = self._texture(px_per_mm, self.margin_mm if margin_mm is None else margin_mm)
        return img

    def texture(self, px_per_mm: float) -> tuple[np.ndarray, np.ndarray]:
        """Texture image and the map from ``grid`` mm to texture pixels, for :mod:`endolab.sim.render`.

        Parameters
        ----------
        px_per_mm : float
            Texture resolution, px per mm.

        Returns
        -------
        image : numpy.ndarray, shape (H, W), uint8
            As :meth:`render` with the pattern's own margin.
        T_texture_grid : numpy.ndarray, shape (3, 3)
            Homogeneous 2-D affine map ``(u, v, 1) = T_texture_grid @ (x, y, 1)`` from grid mm to
            texture pixel coordinates (OpenCV convention: pixel ``j``'s centre is at ``u = j``).
        """
        return self._texture(px_per_mm, self.margin_mm)

    def _texture(self, px_per_mm, margin_mm):
        ppm = check_positive(px_per_mm, "px_per_mm")
        margin = check_positive(margin_mm, "margin_mm", allow_zero=True)
        w, h = self._content_mm
        size_px = _size_px((w + 2 * margin, h + 2 * margin), ppm)
        if size_px[0] * size_px[1] > 400e6:
            raise InputError(
                f"px_per_mm={ppm:g} gives a {size_px[0]} x {size_px[1]} px image (> 400 Mpx); lower px_per_mm"
            )
        img = _to_uint8(self._raster(ppm, size_px, margin))
        ox, oy = self._texture_offset_mm(margin)
        T = np.array([[ppm, 0.0, ox * ppm - 0.5], [0.0, ppm, oy * ppm - 0.5], [0.0, 0.0, 1.0]])
        return img, T

    def printable_bytes(self, fmt: str, dpi: float = 300) -> bytes:
        """The printable file: the pattern at true size, a 10 mm scale bar and a caption, as bytes.

        Print at 100 % ("actual size", no fit-to-page) and check the scale bar with a ruler. The page
        (PDF) or image (PNG) is the pattern's ``size_mm`` plus a strip of at least 12 mm at the bottom
        for the scale bar and the caption (the pattern's parameters); :attr:`printable_size_mm`.
        :func:`endolab.io.printable.save_printable` writes it to a file.

        Parameters
        ----------
        fmt : {"png", "pdf"}
            ``"png"`` (with a pHYs chunk giving ``dpi``) or ``"pdf"`` (page size in points = true
            size, the pattern embedded as a lossless ``dpi`` raster).
        dpi : float
            Raster resolution, dots per inch.

        Returns
        -------
        bytes
            The file's contents.
        """
        if fmt not in ("png", "pdf"):
            raise InputError(f"fmt must be 'png' or 'pdf'; got {fmt!r}")
        dpi = check_positive(dpi, "dpi")
        ppm = dpi / 25.4
        img = self.render(ppm)
        lines = caption_lines(self._caption(), self.size_mm[0])
        if fmt == "png":
            return png_bytes(annotate_png(img, ppm, lines), dpi)
        return pdf_bytes(img, ppm, self.size_mm, lines)

    @property
    def printable_size_mm(self) -> tuple[float, float]:
        """``(width, height)`` of the page of :meth:`printable_bytes`, mm: the pattern's
        ``size_mm`` plus the strip with the scale bar and the caption."""
        lines = caption_lines(self._caption(), self.size_mm[0])
        return (self.size_mm[0], self.size_mm[1] + strip_mm(len(lines)))

    def _caption(self) -> str:
        params = ", ".join(f"{f.name}={getattr(self, f.name)!r}" for f in dataclasses.fields(self))
        name = type(self).__name__
        return f"endolab {name}({params})\nprint at 100 % (actual size); the bar must measure 10 mm"

    def detect(self, image, *, fov_mask=None, **options) -> Detection:  # pragma: no cover - abstract
        raise NotImplementedError


def _default_margin(obj, value: float) -> None:
    if obj.margin_mm is None:
        object.__setattr__(obj, "margin_mm", float(value))
    else:
        object.__setattr__(obj, "margin_mm", check_positive(obj.margin_mm, "margin_mm", allow_zero=True))


# ----------------------------------------------------------------------------------------------------
# the patterns
# ----------------------------------------------------------------------------------------------------


class _SquareCorners(_Pattern):
    """A board of ``(inner_cols + 1) x (inner_rows + 1)`` squares whose points are the inner corners
    (chessboard, ChArUco): ``id = r * inner_cols + c`` at ``((c + 1) * square_mm, (r + 1) * square_mm, 0)``,
    the ``grid`` origin at the outer top-left corner of the squares (OpenCV's ChArUco corner ids)."""

    # subclasses provide inner_cols, inner_rows, square_mm

    @property
    def _content_mm(self):
        return ((self.inner_cols + 1) * self.square_mm, (self.inner_rows + 1) * self.square_mm)

    @property
    def _origin_mm(self):
        return (0.0, 0.0)

    @functools.cached_property
    def points_grid(self) -> np.ndarray:
        """Inner corners in the ``grid`` frame, shape (N, 3), mm; row-major (``id = r * inner_cols + c``)."""
        r, c = np.divmod(np.arange(self.inner_cols * self.inner_rows), self.inner_cols)
        return read_only(
            np.column_stack([(c + 1) * self.square_mm, (r + 1) * self.square_mm, np.zeros(len(c))])
        )

    @functools.cached_property
    def ids(self) -> np.ndarray:
        """Point ids ``0 .. N-1``, shape (N,), int64."""
        return read_only(np.arange(self.inner_cols * self.inner_rows, dtype=np.int64))


@dataclass(frozen=True)
class Chessboard(_SquareCorners):
    """A plain chessboard (checkerboard) with a black top-left square.

    Parameters
    ----------
    inner_cols, inner_rows : int
        Inner corners per row and per column (OpenCV's ``patternSize``), each >= 2. The board has
        ``(inner_cols + 1) x (inner_rows + 1)`` squares.
    square_mm : float
        Side of a square, mm.
    margin_mm : float, optional
        White quiet zone around the squares, mm; one square by default (detectors need it).

    Notes
    -----
    ``points_grid[id]`` with ``id = r * inner_cols + c`` is inner corner ``(c, r)`` at
    ``((c + 1) * square_mm, (r + 1) * square_mm, 0)``; the ``grid`` origin is the outer top-left
    corner of the squares. A partial view yields relative ids (see :mod:`endolab.patterns`).
    """

    inner_cols: int
    inner_rows: int
    square_mm: float
    margin_mm: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "inner_cols", check_int(self.inner_cols, "inner_cols", 2))
        object.__setattr__(self, "inner_rows", check_int(self.inner_rows, "inner_rows", 2))
        object.__setattr__(self, "square_mm", check_positive(self.square_mm, "square_mm"))
        _default_margin(self, self.square_mm)

    def _raster(self, ppm, size_px, margin):
        n_x, n_y = self.inner_cols + 1, self.inner_rows + 1
        xe = margin + self.square_mm * np.arange(n_x + 1)
        ye = margin + self.square_mm * np.arange(n_y + 1)
        j, i = np.meshgrid(np.arange(n_x), np.arange(n_y))
        return _raster_cells(xe, ye, ((i + j) % 2 == 1).astype(float), ppm, size_px)

    def detect(
        self,
        image,
        *,
        fov_mask=None,
        seed: str = "auto",
        coarse_scale: float | None = None,
        grow: bool = True,
        sb_flags: int | None = None,
        min_corners: int = 12,
    ) -> Detection:
        """Find the chessboard's inner corners; every returned label is photometrically verified.

        Parameters
        ----------
        image : numpy.ndarray, shape (H, W) or (H, W, 3) or (H, W, 4), uint8
            Grey, BGR or BGRA; any strides. Other dtypes (16-bit, float) are refused: scale them to
            0..255 first.
        fov_mask : numpy.ndarray (H, W) bool, or FovCircle, optional
            Field of view; corners whose neighbourhood leaves it are not returned.
        seed : {"auto", "sb", "saddle"}
            Where the labelled corners come from. ``"auto"`` (default): the saddle-point graph
            (:mod:`~endolab.patterns.corner_graph`): every X-corner candidate linked to its four edge
            neighbours and labelled in one pass, then refined and checked with the test tolerant of
            real cameras (narrow border squares, a camera's tone curve), the corners it missed grown
            within the board's size. ``"sb"``: ``findChessboardCornersSB``
            (``CALIB_CB_LARGER | CALIB_CB_EXHAUSTIVE``), its labelling checked and, if it is a
            sub-lattice, repaired. ``"saddle"``: saddle points of the Hessian, the first 3 x 3 patch
            that passes the lattice check. ``"sb"`` and ``"saddle"`` grow with the strict test of
            rendered images and give what they gave before ``"auto"`` became the graph (paper 001
            uses them).
        coarse_scale : float, optional
            The scale (0 < s <= 1) of the image the candidates are found in; every corner is refined
            at full resolution. Default: ``"auto"`` picks the largest power of 1/2 that keeps a short
            side of 240 px (and goes an octave down where it finds nothing); ``"sb"`` and ``"saddle"``
            use 0.5 (SB is retried at 1.0 if it finds nothing).
        grow : bool
            Extend the grid over the whole visible board from the labelled corners (True), or keep only
            those (False; with ``seed="sb"`` the SB grid's region, with ``seed="saddle"`` the 3 x 3
            seed).
        sb_flags : int, optional
            Flags for ``findChessboardCornersSB``; default ``CALIB_CB_LARGER | CALIB_CB_EXHAUSTIVE``.
            ``CALIB_CB_ACCURACY`` is unnecessary: every corner is re-refined with ``cornerSubPix``
            (half-window 0.3 x the local square size).
        min_corners : int
            Fewest verified corners accepted.

        Returns
        -------
        Detection
            ``absolute_ids`` is True when the square colours leave one placement on the board (or only
            placements that are symmetries of the board itself: a full view of a board with
            ``inner_cols + inner_rows`` even, whose ids then follow OpenCV's rule, row 0 the higher in
            the image). ``coverage`` < 1 says that part of the board was not found.

        Raises
        ------
        DetectionError
            No board found, its labelling failed the lattice check and could not be repaired, too
            few corners, or the grid is larger than the board (wrong ``inner_cols``/``inner_rows``).
        InputError
            A bad argument or an image that cannot hold a pattern (the message names it).
        """
        gray = as_gray(image)
        if coarse_scale is not None:
            scale = check_positive(coarse_scale, "coarse_scale")
            if scale > 1:
                raise InputError(f"coarse_scale must be in (0, 1]; got {coarse_scale}")
        min_corners = check_int(min_corners, "min_corners", 4)
        mask = resolve_mask(fov_mask, gray.shape)
        if seed not in ("auto", "sb", "saddle"):
            raise InputError(f"seed must be 'auto', 'sb' or 'saddle'; got {seed!r}")
        if seed == "auto":
            return detect_chessboard_graph(self, gray, mask, min_corners, coarse_scale, bool(grow))
        scale = 0.5 if coarse_scale is None else scale
        return detect_chessboard(self, gray, mask, scale, bool(grow), sb_flags, min_corners, seed)


@functools.lru_cache(maxsize=16)
def _cv_charuco(squares_x, squares_y, square_mm, marker_mm, dictionary):
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    board = cv2.aruco.CharucoBoard((squares_x, squares_y), float(square_mm), float(marker_mm), d)
    return board, d


@dataclass(frozen=True)
class CharucoBoard(_SquareCorners):
    """A ChArUco board: a chessboard whose white squares hold ArUco markers, so every corner has an
    absolute id on any partial view at any roll (e.g. after a 180 deg head rotation, paper 000).

    Parameters
    ----------
    squares_x, squares_y : int
        Squares per row and per column (OpenCV's ``(squaresX, squaresY)``), each >= 3.
    square_mm : float
        Side of a square, mm.
    marker_mm : float
        Side of a marker (including its one-module black border), mm; ``< square_mm``.
    dictionary : str
        Name of an OpenCV predefined dictionary (``cv2.aruco.DICT_*``) with at least
        ``squares_x * squares_y // 2`` markers.
    margin_mm : float, optional
        White quiet zone, mm; one square by default.

    Notes
    -----
    Layout, marker ids and corner ids are OpenCV's (``cv2.aruco.CharucoBoard``): corner id
    ``r * (squares_x - 1) + c`` at ``((c + 1) * square_mm, (r + 1) * square_mm, 0)``. The top-left
    square is black. Use :meth:`endoscope_plate` for endoscope images.
    """

    squares_x: int
    squares_y: int
    square_mm: float
    marker_mm: float
    dictionary: str = "DICT_4X4_1000"
    margin_mm: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "squares_x", check_int(self.squares_x, "squares_x", 3))
        object.__setattr__(self, "squares_y", check_int(self.squares_y, "squares_y", 3))
        s = check_positive(self.square_mm, "square_mm")
        m = check_positive(self.marker_mm, "marker_mm")
        object.__setattr__(self, "square_mm", s)
        object.__setattr__(self, "marker_mm", m)
        if not m < s:
            raise InputError(f"marker_mm must be smaller than square_mm; got marker_mm={m} >= square_mm={s}")
        if not (
            isinstance(self.dictionary, str)
            and self.dictionary.startswith("DICT_")
            and hasattr(cv2.aruco, self.dictionary)
        ):
            raise InputError(
                "dictionary must name an OpenCV predefined ArUco dictionary "
                f"such as 'DICT_4X4_1000'; got {self.dictionary!r}"
            )
        n_markers = self.squares_x * self.squares_y // 2
        _, d = _cv_charuco(self.squares_x, self.squares_y, s, m, self.dictionary)
        if n_markers > d.bytesList.shape[0]:
            raise InputError(
                f"a {self.squares_x} x {self.squares_y} board needs "
                f"{n_markers} markers but {self.dictionary} has "
                f"{d.bytesList.shape[0]}; use a larger dictionary (e.g. DICT_4X4_1000) or fewer squares"
            )
        _default_margin(self, s)

    @classmethod
    def endoscope_plate(cls) -> CharucoBoard:
        """The recommended plate for laparoscope calibration at 7-9 cm: 31 x 31 squares of 4 mm with
        3 mm DICT_4X4_1000 markers (124 mm x 124 mm of squares, 900 corners, 480 markers).

        Why these numbers: the feasibility study's 3.2 mm squares with 0.7 x markers give marker
        modules (4 data + 2 border bits across a marker) of 0.37 mm, about 3-5 px at 7-9 cm on a
        1280 x 720 scope, and most markers were lost under blur (``specs/single_image_calibration.md``
        section 5.3). 3 mm markers on 4 mm squares give 0.5 mm modules (1.34 x; about 6 px at the
        image centre at 8 cm with f = 950 px), while 4 mm squares still put about 300 corners into a
        typical view (the study asks for >= 200 well-spread corners). Measured on eight renders at
        70-90 mm, tilt 20-45 deg, radial distortion, circular field of view (endolab renderer;
        verified corners, median (min), clean: blur 0.8 px, noise 2, JPEG q90 / hard: blur 1.6 px,
        noise 5, JPEG q70): the study's 3.2 mm plate 445 (370) / 128 (50), i.e. 70 % lost under
        blur; this plate 306 (284) / 186 (127); a 5 mm plate with 3.75 mm markers 222 (175) /
        173 (145), more robust to blur but with fewer corners when sharp. 31 rows is odd, so
        OpenCV's legacy and current ChArUco layouts coincide.
        """
        return cls(31, 31, 4.0, 3.0, "DICT_4X4_1000")

    @property
    def inner_cols(self) -> int:
        """Inner corners per row, ``squares_x - 1``."""
        return self.squares_x - 1

    @property
    def inner_rows(self) -> int:
        """Inner corners per column, ``squares_y - 1``."""
        return self.squares_y - 1

    def opencv_board(self):
        """OpenCV's board and its marker dictionary (cached).

        Returns
        -------
        board : cv2.aruco.CharucoBoard
        dictionary : cv2.aruco.Dictionary
        """
        return _cv_charuco(self.squares_x, self.squares_y, self.square_mm, self.marker_mm, self.dictionary)

    @functools.cached_property
    def marker_squares(self) -> np.ndarray:
        """``(marker_id, square_col, square_row)`` for every marker, shape (K, 3), int64 (OpenCV layout)."""
        board, _ = self.opencv_board()
        ids = np.asarray(board.getIds()).ravel()
        centres = np.asarray(board.getObjPoints(), dtype=np.float64).reshape(-1, 4, 3).mean(axis=1)
        sq = np.floor(centres[:, :2] / self.square_mm).astype(np.int64)
        return read_only(np.column_stack([ids, sq]))

    def _raster(self, ppm, size_px, margin):
        s, m = self.square_mm, self.marker_mm
        _, d = self.opencv_board()
        n_mod = int(d.markerSize) + 2
        inset = (s - m) / 2.0
        local = np.concatenate([[0.0], inset + m * np.arange(n_mod + 1) / n_mod, [s]])
        xe = np.unique(np.round((np.arange(self.squares_x)[:, None] * s + local[None, :]).ravel(), 12))
        ye = np.unique(np.round((np.arange(self.squares_y)[:, None] * s + local[None, :]).ravel(), 12))
        xc, yc = (xe[:-1] + xe[1:]) / 2, (ye[:-1] + ye[1:]) / 2
        col, row = np.floor(xc / s).astype(int), np.floor(yc / s).astype(int)
        values = np.zeros((len(yc), len(xc)))  # black squares by default
        mk = self.marker_squares
        bits = {int(i): cv2.aruco.generateImageMarker(d, int(i), n_mod, borderBits=1) > 0 for i in mk[:, 0]}
        marker_at = {(int(c_), int(r_)): int(i) for i, c_, r_ in mk}
        for (c_, r_), i in marker_at.items():
            cols = np.flatnonzero(col == c_)
            rows = np.flatnonzero(row == r_)
            fx = (xc[cols] - c_ * s - inset) / m
            fy = (yc[rows] - r_ * s - inset) / m
            mx = np.floor(fx * n_mod).astype(int)
            my = np.floor(fy * n_mod).astype(int)
            inside_x = (fx > 0) & (fx < 1)
            inside_y = (fy > 0) & (fy < 1)
            block = np.ones((len(rows), len(cols)))  # the white square around the marker
            sub = bits[i][np.clip(my, 0, n_mod - 1)][:, np.clip(mx, 0, n_mod - 1)]
            block = np.where(inside_y[:, None] & inside_x[None, :], sub.astype(float), block)
            values[np.ix_(rows, cols)] = block
        return _raster_cells(xe + margin, ye + margin, values, ppm, size_px)

    def detect(
        self,
        image,
        *,
        fov_mask=None,
        min_corners: int = 8,
        refine_subpix: bool = True,
        use_opencv_interpolation: bool | None = None,
        aruco_params=None,
    ) -> Detection:
        """Find ChArUco corners with absolute ids; ids inconsistent with their neighbours are removed.

        Parameters
        ----------
        image : numpy.ndarray, shape (H, W) or (H, W, 3), uint8
        fov_mask : numpy.ndarray (H, W) bool, or FovCircle, optional
            Field of view; corners whose neighbourhood leaves it are not returned.
        min_corners : int
            Fewest verified corners accepted (>= 4).
        refine_subpix : bool
            Re-refine each corner with ``cornerSubPix``, half-window 0.13 x the local square (the
            markers start 0.125-0.15 square inside each white square, so a larger window would
            reach them).
        use_opencv_interpolation : bool, optional
            True: ``CharucoDetector`` with ``checkMarkers = False`` (needs OpenCV >= 4.11). False:
            detect markers with ``ArucoDetector`` and interpolate corners from each corner's two
            adjacent markers here (what OpenCV does without a camera matrix). Default: True when
            ``checkMarkers`` exists.
        aruco_params : cv2.aruco.DetectorParameters, optional
            Marker-detector settings; endolab's defaults
            (:func:`~endolab.patterns.charuco_detect.default_aruco_params`) otherwise.

        Returns
        -------
        Detection
            ``absolute_ids`` is True.

        Raises
        ------
        DetectionError
            Fewer than ``min_corners`` verified corners.
        """
        gray = as_gray(image)
        min_corners = check_int(min_corners, "min_corners", 4)
        mask = resolve_mask(fov_mask, gray.shape)
        if use_opencv_interpolation is None:
            use_opencv_interpolation = HAS_CHECK_MARKERS
        if use_opencv_interpolation and not HAS_CHECK_MARKERS:
            raise InputError(
                "use_opencv_interpolation=True needs "
                "CharucoParameters.checkMarkers (OpenCV >= 4.11); this is "
                f"OpenCV {cv2.__version__}: pass False or None"
            )
        if aruco_params is not None and not isinstance(aruco_params, cv2.aruco.DetectorParameters):
            raise InputError(
                f"aruco_params must be a cv2.aruco.DetectorParameters; got {type(aruco_params).__name__}"
            )
        return detect_charuco(
            self, gray, mask, min_corners, bool(refine_subpix), bool(use_opencv_interpolation), aruco_params
        )


@dataclass(frozen=True)
class DotGrid(_Pattern):
    """A grid of black dots on white, as OpenCV's ``findCirclesGrid`` expects.

    Parameters
    ----------
    cols, rows : int
        Dots per row and number of rows (OpenCV's ``patternSize``), each >= 2 (>= 3 dots in all).
    spacing_mm : float
        Symmetric grid: centre distance along rows and columns. Asymmetric grid (OpenCV's
        convention): row spacing; dots of one row are ``2 * spacing_mm`` apart and odd rows are
        shifted by ``spacing_mm``, i.e. dot ``(j, i)`` is at ``((2 j + i % 2) s, i s)``.
    diameter_mm : float
        Dot diameter, mm; at most 0.7 x the smallest centre distance (the centroid window needs room).
    asymmetric : bool
        OpenCV's asymmetric circles grid.
    margin_mm : float, optional
        White margin around the dots' extent, mm; ``spacing_mm`` by default.

    Notes
    -----
    The ``grid`` origin is the centre of dot 0 (top-left); ``id = i * cols + j``. Detection needs the
    whole grid in view.
    """

    cols: int
    rows: int
    spacing_mm: float
    diameter_mm: float
    asymmetric: bool = False
    margin_mm: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "cols", check_int(self.cols, "cols", 2))
        object.__setattr__(self, "rows", check_int(self.rows, "rows", 2))
        s = check_positive(self.spacing_mm, "spacing_mm")
        d = check_positive(self.diameter_mm, "diameter_mm")
        object.__setattr__(self, "spacing_mm", s)
        object.__setattr__(self, "diameter_mm", d)
        object.__setattr__(self, "asymmetric", bool(self.asymmetric))
        nearest = s * math.sqrt(2.0) if self.asymmetric else s
        if d > 0.7 * nearest:
            raise InputError(
                f"diameter_mm={d} is too large for the dot spacing "
                f"(nearest centre distance {nearest:.4g} mm); "
                f"use diameter_mm <= {0.7 * nearest:.4g}"
            )
        _default_margin(self, s)

    @functools.cached_property
    def points_grid(self) -> np.ndarray:
        """Dot centres in the ``grid`` frame, shape (N, 3), mm, row-major (OpenCV's order)."""
        i, j = np.divmod(np.arange(self.cols * self.rows), self.cols)
        x = (2 * j + i % 2) * self.spacing_mm if self.asymmetric else j * self.spacing_mm
        return read_only(np.column_stack([x, i * self.spacing_mm, np.zeros(len(i))]).astype(np.float64))

    @functools.cached_property
    def ids(self) -> np.ndarray:
        """Dot ids ``0 .. N-1``, shape (N,), int64."""
        return read_only(np.arange(self.cols * self.rows, dtype=np.int64))

    @property
    def _content_mm(self):
        p = self.points_grid
        return (float(p[:, 0].max()) + self.diameter_mm, float(p[:, 1].max()) + self.diameter_mm)

    @property
    def _origin_mm(self):
        return (self.diameter_mm / 2, self.diameter_mm / 2)

    def _raster(self, ppm, size_px, margin):
        ox, oy = self._texture_offset_mm(margin)
        centres = self.points_grid[:, :2] + np.array([ox, oy])
        return _raster_discs(centres, self.diameter_mm / 2, ppm, size_px)

    def detect(self, image, *, fov_mask=None) -> Detection:
        """Find all dots (``findCirclesGrid``), refine their centroids, and cross-check neighbours.

        Parameters
        ----------
        image : numpy.ndarray, shape (H, W) or (H, W, 3), uint8
        fov_mask : numpy.ndarray (H, W) bool, or FovCircle, optional

        Returns
        -------
        Detection
            ``absolute_ids`` is False when the grid looks the same rotated by 180 deg (symmetric
            grids, also by 90 deg when ``cols == rows``; asymmetric grids with an even number of
            rows): the ids are then right up to that rotation.

        Raises
        ------
        DetectionError
            The full grid was not found, or dot positions disagree with their neighbours.
        """
        gray = as_gray(image)
        mask = resolve_mask(fov_mask, gray.shape)
        return detect_dotgrid(self, gray, mask)


@dataclass(frozen=True)
class SingleDot(_Pattern):
    """One black dot on white: the invariant point of paper 002 (a 1 mm dot in the paper).

    Parameters
    ----------
    diameter_mm : float
        Dot diameter, mm.
    margin_mm : float, optional
        White margin around the dot, mm; ``5 * diameter_mm`` by default.

    Notes
    -----
    The ``grid`` origin is the dot's centre; ``points_grid = [[0, 0, 0]]``, ``ids = [0]``.
    """

    diameter_mm: float = 1.0
    margin_mm: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "diameter_mm", check_positive(self.diameter_mm, "diameter_mm"))
        _default_margin(self, 5.0 * self.diameter_mm)

    @functools.cached_property
    def points_grid(self) -> np.ndarray:
        """The dot centre, shape (1, 3), mm."""
        return read_only(np.zeros((1, 3)))

    @functools.cached_property
    def ids(self) -> np.ndarray:
        """``[0]``."""
        return read_only(np.zeros(1, dtype=np.int64))

    @property
    def _content_mm(self):
        return (self.diameter_mm, self.diameter_mm)

    @property
    def _origin_mm(self):
        return (self.diameter_mm / 2, self.diameter_mm / 2)

    def _raster(self, ppm, size_px, margin):
        ox, oy = self._texture_offset_mm(margin)
        return _raster_discs(np.array([[ox, oy]]), self.diameter_mm / 2, ppm, size_px)

    def detect(
        self,
        image,
        *,
        fov_mask=None,
        min_area_px: float = 12.0,
        max_area_px: float | None = None,
        min_fill: float = 0.85,
    ) -> Detection:
        """Find the one dark elliptical blob and return the centre of its image.

        Parameters
        ----------
        image : numpy.ndarray, shape (H, W) or (H, W, 3), uint8
        fov_mask : numpy.ndarray (H, W) bool, or FovCircle, optional
            Only blobs entirely inside are considered.
        min_area_px, max_area_px : float
            Accepted blob area, px^2 (``max_area_px`` defaults to 5 % of the image).
        min_fill : float
            Least ratio of the blob's area to its fitted ellipse's area (1 for a perfect ellipse).

        Returns
        -------
        Detection
            One point; ``diagnostics`` holds the ellipse: full axis lengths ``ellipse_axes_px`` (major,
            minor; from the blob's intensity moments, blur widens them slightly) and the major axis's
            direction ``ellipse_angle_deg``.

        Notes
        -----
        The returned point is the intensity-weighted centroid of the blob's darkness, i.e. the
        centre of the imaged ellipse. In a tilted view that is not the projection of the dot's
        centre (perspective shifts it by a fraction of a pixel to pixels depending on tilt and dot
        size). :func:`~endolab.patterns.detect_dot` (paper 002's detector) measures the ellipse as a
        conic and moves its centre to the projected centre of the disc, given the plane's normal.

        Raises
        ------
        DetectionError
            No dot-like blob, or more than one.
        """
        gray = as_gray(image)
        mask = resolve_mask(fov_mask, gray.shape)
        min_area = check_positive(min_area_px, "min_area_px")
        max_area = 0.05 * gray.size if max_area_px is None else check_positive(max_area_px, "max_area_px")
        if not 0 < min_fill <= 1:
            raise InputError(f"min_fill must be in (0, 1]; got {min_fill}")
        return detect_single_dot(self, gray, mask, min_area, max_area, float(min_fill))


def detect_pattern(pattern, image, **options) -> Detection:
    """Detect ``pattern`` in ``image``: the same as ``pattern.detect(image, **options)``.

    Parameters
    ----------
    pattern : Chessboard, CharucoBoard, DotGrid or SingleDot
    image : numpy.ndarray, uint8
    **options
        Keyword options of that pattern's ``detect`` (e.g. ``fov_mask``).

    Returns
    -------
    Detection
    """
    if not isinstance(pattern, _Pattern):
        raise InputError(
            "pattern must be an endolab pattern (Chessboard, CharucoBoard, "
            f"DotGrid, SingleDot); got {type(pattern).__name__}"
        )
    return pattern.detect(image, **options)
