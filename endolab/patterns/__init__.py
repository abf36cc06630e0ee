"""Calibration patterns: exact geometry, printable files, textures, and detection that can be trusted.

Patterns and their ``grid`` frame
---------------------------------
Every pattern is a frozen dataclass whose points live in the ``grid`` frame, in mm, on the plane
``z = 0``: ``x`` runs along the pattern's columns (to the right on the printout), ``y`` along its
rows (down the printout), so ``z`` points *into* the printed surface and a camera looking at the
front of the pattern sees it with ``z > 0`` ahead (OpenCV's ``rvec, tvec`` is ``T_cam_grid``).

=====================  ==================================================  ===========================
pattern                origin of ``grid``                                  points and ``ids``
=====================  ==================================================  ===========================
:class:`Chessboard`    outer top-left corner of the top-left black square  inner corners, ``r * C + c``
:class:`CharucoBoard`  outer top-left corner of the top-left square        inner corners, OpenCV ids
:class:`DotGrid`       centre of the first (top-left) dot                  dot centres, OpenCV order
:class:`SingleDot`     centre of the dot                                   the dot centre, ``0``
=====================  ==================================================  ===========================

(``C`` = ``inner_cols``.)

A chessboard with ``inner_cols x inner_rows`` inner corners has ``(inner_cols + 1) x (inner_rows + 1)``
squares, inner corner ``(c, r)`` at ``((c + 1) s, (r + 1) s, 0)``, and a black top-left square, so
the square right-below corner ``(c, r)`` is black when ``c + r`` is even. The ChArUco board uses the
same frame and the same corner numbering (OpenCV's ``CharucoBoard.getChessboardCorners()``), so a
``Chessboard(n - 1, m - 1, s)`` and a ``CharucoBoard(n, m, s, ...)`` share corner coordinates.
``size_mm`` includes a white quiet zone of ``margin_mm`` on every side.

Rendering is exact: chessboards and ChArUco boards are piecewise constant on axis-aligned cells, so
every texture pixel gets the exact area fraction of black it covers (a separable box filter, no
supersampling error); dots are supersampled 4 x 4 with an analytic edge ramp in each sub-sample.

Detection guarantees
--------------------
``pattern.detect(image)`` returns a :class:`Detection` or raises :class:`~endolab.errors.DetectionError`.
It never returns a point whose id is wrong (for a chessboard: whose lattice label is wrong):

* **Chessboard.** The default (``seed="auto"``) is the saddle-point graph (:mod:`.corner_graph`):
  X-corner candidates, each with its bright diagonal from the Hessian, linked to their four edge
  neighbours (the nearest opposite-polarity candidate in each quadrant between the diagonals, links
  mutual) and labelled in one pass (lattice steps composed along a breadth-first tree); every labelled
  corner is refined at full resolution and checked photometrically with the test tolerant of real
  cameras (:func:`~endolab.patterns.lattice.x_junction`'s ``open_sides``: on a side without lattice
  neighbour only 0.2 of a square is sampled, so border squares a paper's edge cuts to 0.3 keep their
  corners; the edge samples are compared with their median, not the mid level, for a camera's tone
  curve); corners the graph missed are grown within the board's size, and the whole grid is checked
  again (:func:`check_chessboard_labelling`: each labelled corner must be an X-junction on the
  crossing of its four edges, with a polarity that alternates with ``c + r``; each labelled cell must
  be uniform with the colour its corner predicts). ``seed="sb"`` (OpenCV's ``findChessboardCornersSB``,
  ``CALIB_CB_LARGER | CALIB_CB_EXHAUSTIVE``, its labelling checked and sub-lattices repaired; SB's
  labelling of a partial board is not trusted, ``specs/single_image_calibration.md`` section 5, OpenCV
  issue #15712) and ``seed="saddle"`` (the first verified 3 x 3 patch of saddle points) grow with the
  strict test made for rendered images (local-homography prediction from the 5 x 5 labelled
  neighbourhood, ``cornerSubPix`` with a half-window of 0.3 x the local square size, a shift limit of
  0.25 square) and return what they returned before the graph. Corners whose nearest lattice neighbour
  is closer than 8 px (extreme foreshortening) are not returned: they cannot be localised to a fraction
  of a pixel.
  A partial view of a plain chessboard does not tell *which* part of the board is seen: ids are then
  relative (``Detection.absolute_ids == False``): the detected grid is placed with its first
  (top-left) corner at inner corner (0, 0) (or the next corner if needed to keep the square colours
  right), so the object points are the true ones moved by a symmetry of the lattice (a whole-square
  translation and/or a rotation by a multiple of 90 deg in the board plane). That does not affect
  intrinsic calibration (single-image calibration needs no absolute ids); for poses, consistent ids
  across views, or views after a head rotation, use a :class:`CharucoBoard`. Ids are absolute when
  the colours leave a single placement (e.g. a full view of a board with ``inner_cols + inner_rows``
  odd), or only placements that are symmetries of the board itself (a full view of a board with
  ``inner_cols + inner_rows`` even, which looks the same turned by 180 deg): those follow OpenCV's
  rule, row 0 the one higher in the image. ``docs/detection.md`` has which pattern to use and the
  detector's numbers on real photographs.
* **CharucoBoard.** OpenCV's ``CharucoDetector`` with ``CharucoParameters.checkMarkers = False``
  (its ``checkBoard`` heuristic rejects valid boards under strong perspective, opencv#25850; on
  OpenCV < 4.11, which lacks that flag, endolab interpolates the corners from the detected markers
  itself). Every corner is then cross-checked against its neighbours: a homography fitted to the
  nearest other corners (by board position) must predict it within ``max(1 px, 0.1 square)``;
  inconsistent corners (mis-decoded markers) are removed one at a time, worst first; corners with
  too few neighbours to be checked are not returned. Corners are re-refined with ``cornerSubPix``
  inside the white gap between the corner and the markers; where that gap is under 2.5 px the
  corner is dropped.
* **DotGrid.** ``findCirclesGrid`` (full view only), centroid refinement, and the same neighbour
  homography check.
* **SingleDot.** Exactly one dark, elliptical blob must be found; its centre is the intensity-weighted
  centroid of its darkness (the centre of the imaged ellipse). Under perspective the imaged centre
  of a disc is *not* the projection of the disc's centre (the offset grows with tilt and with the
  dot's size relative to its distance). :func:`detect_dot` (paper 002's detector) measures the ellipse
  as a conic in undistorted coordinates and returns the projected centre of the disc when the plane's
  normal is known (``n_cam``, or resolved from a stereo pair by :func:`stereo_normal`).

``fov_mask`` (a boolean image or a :class:`FovCircle` from :func:`fit_fov_circle`) limits the search
to the endoscope's circular field of view and rejects features whose neighbourhood leaves it.

Printable files are encoded without matplotlib (the core layers may not import it, see
``tests/test_architecture.py``): PNG with a ``pHYs`` chunk, PDF by a minimal writer. A pattern's
``printable_bytes("pdf")`` returns the file's bytes; :func:`endolab.io.printable.save_printable`
writes them (the core does not touch files).

Modules
-------
==========================  ===============================================================================
module                      contents
==========================  ===============================================================================
:mod:`.boards`              the patterns: geometry, exact rasterisation, ``detect``, :func:`detect_pattern`
:mod:`.detection`           :class:`Detection`, :class:`FovCircle`, input checks, reference comparison
:mod:`.printable`           PNG and PDF bytes of a printable pattern
:mod:`.fov`                 :func:`fit_fov_circle`
:mod:`.lattice`             :func:`check_chessboard_labelling`, X-junction tests, corner localisation
:mod:`.corner_graph`        the saddle-point graph: candidates, edge links, labels in one pass
:mod:`.chessboard_detect`   the graph's checks, seeds (SB, saddle points), lattice growth, placement
:mod:`.neighbours`          local homographies; the neighbour check of ChArUco corners and dots
:mod:`.charuco_detect`      the ChArUco detector
:mod:`.dot_detect`          dot-grid and single-dot detectors; paper 002's :func:`detect_dot`
==========================  ===============================================================================

OpenCV versions
---------------
Written against OpenCV 5.1 and 4.8+: ``cv2.aruco.CharucoBoard((sx, sy), square, marker, dictionary)``,
``cv2.aruco.CharucoDetector`` (4.7+), ``CharucoParameters.checkMarkers`` (added by opencv#26824 in
January 2025, i.e. 4.11+; used when present, otherwise corners are interpolated from the markers here),
``findChessboardCornersSBWithMeta`` (4.3+). The ChArUco layout is OpenCV's current one; boards with
an odd number of rows are identical in the legacy (< 4.6) layout.
"""

from .boards import CharucoBoard, Chessboard, DotGrid, SingleDot, detect_pattern
from .detection import Detection, FovCircle, ReferenceAgreement, compare_with_reference
from .dot_detect import DotObservation, cone_normals, detect_dot, dot_centre_from_normal, stereo_normal
from .fov import fit_fov_circle
from .lattice import LatticeCheck, check_chessboard_labelling

__all__ = [
    "Chessboard",
    "CharucoBoard",
    "DotGrid",
    "SingleDot",
    "Detection",
    "FovCircle",
    "ReferenceAgreement",
    "compare_with_reference",
    "LatticeCheck",
    "fit_fov_circle",
    "detect_pattern",
    "check_chessboard_labelling",
    "DotObservation",
    "detect_dot",
    "dot_centre_from_normal",
    "cone_normals",
    "stereo_normal",
]
