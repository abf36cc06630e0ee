"""``endolab calibrate hand-eye``: the scope's hand-eye from paired poses, in paper 001's three set-ups.

Each view pairs the scope marker's pose ``A = T_tracker_scope[i]``, the pattern's pose in the camera
``T_cam_grid[i]`` (the inverse of paper 001's ``C``) and, with a tracked board, the board marker's pose
``B = T_tracker_gridmarker[i]``. Frames as ``docs/conventions.md``; paper 001 compares the three
(Sect. 2.1-2.3, Fig. 1 c-d and Fig. 4 c):

``moving-scope`` (AX = XB; the scope moves, the pattern stays still)
    ``T_tracker_scope[i] @ T_scope_cam @ T_cam_grid[i] == T_tracker_grid`` with ``T_tracker_grid`` a
    nuisance: :func:`endolab.solvers.handeye.solve_hand_eye`, bound
    :func:`endolab.solvers.bounds.hand_eye_bound`.
``tracked-board`` (AX = YB; the scope moves, the tracked board stays still)
    ``T_tracker_scope[i] @ T_scope_cam == T_tracker_grid @ T_grid_cam[i]``: X = ``T_scope_cam`` and the
    robot-world solver's Y = ``T_tracker_grid`` (the pattern in the tracker, paper 001's "transformation
    from the OTS to the board") together, :func:`endolab.solvers.robot_world.solve_robot_world`, bound
    :func:`endolab.solvers.bounds.robot_world_bound`. The board marker, which must not move, then gives
    the pattern in its frame, ``T_gridmarker_grid = inv(mean_i T_tracker_gridmarker[i]) @ T_tracker_grid``
    (as the paper-001 experiment does).
``moving-board`` (AX = BYC; the tracked board moves, the scope stays still)
    ``T_tracker_scope[i] @ T_scope_cam == T_tracker_gridmarker[i] @ T_gridmarker_grid @ T_grid_cam[i]``
    (paper 001, Sect. 2.3): X = ``T_scope_cam``, Y = ``T_gridmarker_grid`` (the pattern in the board
    marker), C = ``T_grid_cam``, :func:`endolab.solvers.axbyc.solve_axbyc`, bound
    :func:`endolab.solvers.bounds.axbyc_bound` (both markers' noise).

The body a set-up holds still (the board for ``tracked-board``, the scope for ``moving-board``) is
checked: its largest deviation from its mean pose must stay within a tolerance, by default six times
the tracker's 3-D noise RMS (``6 sqrt(3) sigma``: 2.6 mm and 3.0 deg for the default 0.25 mm and
0.005 rad per axis), far above the scatter of a still marker and far below a body that was moved; a
still body that moved means the set-up or the pose files (scope and board swapped) are not the ones
recorded. The closed forms are used as they are (no refinement); residuals per view are the
consistency of the absolute form, outliers are views whose residual exceeds
:data:`~endolab.acquire.calibrate.OUTLIER_FACTOR` times the median or whose chi-square under the noise
model is improbable. Nothing here writes a file.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .. import se3
from ..errors import InputError
from ..solvers.axbyc import AXBYC_METHODS, solve_axbyc
from ..solvers.bounds import axbyc_bound, hand_eye_bound, robot_world_bound
from ..solvers.handeye import HAND_EYE_METHODS, solve_hand_eye
from ..solvers.handeye_model import PoseNoise
from ..solvers.robot_world import ROBOT_WORLD_METHODS, solve_robot_world
from .calibrate import OUTLIER_FACTOR, CalibrationReport, CalibrationRun, cone_deg, flag_outliers

__all__ = [
    "HAND_EYE_SETUPS",
    "SETUP_METHODS",
    "DEFAULT_METHODS",
    "check_setup",
    "still_motion",
    "calibrate_hand_eye_poses",
]

#: The set-ups of ``endolab calibrate hand-eye --setup`` (see the module docstring).
HAND_EYE_SETUPS = ("moving-scope", "tracked-board", "moving-board")
_EQUATION = {"moving-scope": "AX = XB", "tracked-board": "AX = YB", "moving-board": "AX = BYC"}
#: The default closed form of each set-up: Tsai (moving-scope, as before the set-ups existed) and the
#: solvers' own defaults.
DEFAULT_METHODS = {"moving-scope": "park", "tracked-board": "kronecker", "moving-board": "rotation-first"}
_STILL_SIGMAS = 6.0  # the still-body tolerance, in units of the tracker's 3-D noise RMS
_MIN_VIEWS = 3


#: The closed forms each set-up takes: the solvers' own method names.
SETUP_METHODS = {
    "moving-scope": HAND_EYE_METHODS,
    "tracked-board": ROBOT_WORLD_METHODS,
    "moving-board": AXBYC_METHODS,
}


_BOARD_POSES = "--board-poses PATH (T_tracker_gridmarker per view, in the order of the other poses)"


def check_setup(setup: str, method: str | None, has_board: bool, *, board_option: str = _BOARD_POSES) -> str:
    """Check a set-up, its method and whether board poses are given, before any work.

    Parameters
    ----------
    setup : str
        One of :data:`HAND_EYE_SETUPS`.
    method : str or None
        A method of :data:`SETUP_METHODS` ``[setup]``; None for the set-up's default.
    has_board : bool
        Whether the board marker's poses are given: required by ``tracked-board`` and
        ``moving-board``, refused by ``moving-scope`` (a board given there is a forgotten ``--setup``).
    board_option : str
        Where the board's poses come from, as the message asks for them (``--board-poses PATH ...``).

    Returns
    -------
    str
        The method to use.

    Raises
    ------
    InputError
        The message names the option to change (``--setup``, ``--method``, ``--board-poses``).
    """
    if setup not in HAND_EYE_SETUPS:
        raise InputError(f"--setup must be one of {', '.join(HAND_EYE_SETUPS)}; got {setup!r}")
    if setup == "moving-scope" and has_board:
        raise InputError(
            f"a tracked board was given ({board_option.split()[0]}) but --setup is moving-scope (AX = XB, "
            "the pattern untracked); pass --setup tracked-board (the board still) or moving-board (the "
            "board moved), or drop it"
        )
    if setup != "moving-scope" and not has_board:
        raise InputError(
            f"--setup {setup} ({_EQUATION[setup]}) needs the board marker's poses: {board_option}"
        )
    if method is None:
        return DEFAULT_METHODS[setup]
    if method not in SETUP_METHODS[setup]:
        raise InputError(
            f"--method {method} is not a {setup} ({_EQUATION[setup]}) method; choose one of "
            f"{', '.join(SETUP_METHODS[setup])}"
        )
    return method


def still_motion(T_tracker_body) -> tuple[float, float]:
    """How far a body meant to be still moved: the largest deviation of its poses from their mean.

    Parameters
    ----------
    T_tracker_body : array_like, shape (N, 4, 4)
        The body's marker in the tracker, mm.

    Returns
    -------
    trans_mm : float
        Largest distance of the marker's origin from its mean position, mm.
    rot_deg : float
        Largest rotation from the mean orientation (chordal mean), deg.
    """
    T = np.asarray(T_tracker_body, float)
    mean = se3.average_transforms(T)
    return float(np.max(se3.trans_err_mm(T, mean))), float(np.max(se3.rot_err_deg(T, mean)))


def _still_tolerance(tracker_sigma, still_tol) -> tuple[float, float]:
    k = _STILL_SIGMAS * math.sqrt(3.0)
    default = (k * float(tracker_sigma[0]), math.degrees(k * float(tracker_sigma[1])))
    given = (None, None) if still_tol is None else tuple(still_tol)
    if len(given) != 2:
        raise InputError(f"still_tol must be (mm, deg); got {still_tol!r}")
    tol = tuple(d if g is None else float(g) for g, d in zip(given, default, strict=True))
    if not all(v > 0 for v in tol):  # NaN fails too
        raise InputError(f"--still-tol-mm and --still-tol-deg must be > 0; got {tol[0]!r} mm, {tol[1]!r} deg")
    return tol


def _check_still(T: np.ndarray, setup: str, tol: tuple[float, float]) -> tuple[float, float]:
    mm, deg = still_motion(T)
    if mm <= tol[0] and deg <= tol[1]:
        return mm, deg
    body, other = ("scope", "board") if setup == "moving-board" else ("board", "scope")
    hint = (
        "clamp the scope while the board moves; if the scope was the one moved, use --setup "
        "moving-scope or tracked-board, or check that --scope-poses and --board-poses (--tool and "
        "--board-tool) are not swapped"
        if setup == "moving-board"
        else "keep the board still while the scope moves; if the board was moved (the scope held still), "
        "use --setup moving-board"
    )
    raise InputError(
        f"--setup {setup} holds the {body} still while the {other} moves, but the {body} marker moved by "
        f"up to {mm:.2f} mm and {deg:.2f} deg from its mean pose (tolerance {tol[0]:.2f} mm, {tol[1]:.2f} "
        f"deg); {hint} (--still-tol-mm/--still-tol-deg allow a drifting hand)"
    )


def _paired(scope, camera, board):
    """Finite views of the scope, camera (and board) poses, paired by order: ``(A, C, B, idx, n)``."""
    arrays = [np.asarray(scope.T_tracker_tool, float), np.asarray(camera.T_tracker_tool, float)]
    if board is not None:
        arrays.append(np.asarray(board.T_tracker_tool, float))
    counts = [len(a) for a in arrays]
    if len(set(counts)) > 1:
        names = ("scope", "camera", "board")
        have = [f"{c} {n} poses" for c, n in zip(counts, names, strict=False)]
        raise InputError(
            f"{', '.join(have[:-1])} but {have[-1]}; hand-eye pairs them by order, so give one of each "
            "per view"
        )
    n = counts[0]
    ok = np.ones(n, bool)
    for a in arrays:
        ok &= np.all(np.isfinite(a.reshape(n, -1)), axis=1)
    if ok.sum() < _MIN_VIEWS:
        raise InputError(
            f"{int(ok.sum())} views with every pose; hand-eye needs at least {_MIN_VIEWS} (in practice 10-20)"
        )
    A, C = arrays[0][ok], arrays[1][ok]
    B = arrays[2][ok] if len(arrays) == 3 else None
    return A, C, B, np.flatnonzero(ok), n


def _solve(setup: str, method: str, A, C, B, tn, cn, corners=None):
    """``(result, bound)``: one set-up's closed form and its Cramér-Rao bound at the estimate; with
    ``corners`` (moving-scope only), the closed form refined by ML on the corners and their bound."""
    if corners is not None:
        r = solve_hand_eye(A, C, method=method, tracker_noise=tn, corners=corners, refine=True)
        return r, hand_eye_bound(A, r.T_scope_cam, r.T_tracker_grid, tracker_noise=tn, corners=corners)
    noise = {"tracker_noise": tn, "camera_noise": cn, "refine": False}
    if setup == "moving-board":
        r = solve_axbyc(A, B, C, method=method, gridmarker_noise=tn, **noise)
        return r, axbyc_bound(A, B, r.T_scope_cam, r.T_gridmarker_grid, tracker_noise=tn, camera_noise=cn)
    solve, bound = (
        (solve_hand_eye, hand_eye_bound)
        if setup == "moving-scope"
        else (solve_robot_world, robot_world_bound)
    )
    r = solve(A, C, method=method, **noise)
    return r, bound(A, r.T_scope_cam, r.T_tracker_grid, tracker_noise=tn, camera_noise=cn)


def calibrate_hand_eye_poses(
    scope,
    camera,
    method: str | None = None,
    *,
    board=None,
    setup: str = "moving-scope",
    tracker_sigma: tuple[float, float] = (0.25, 0.005),
    camera_sigma: tuple[float, float] = (0.5, 0.005),
    still_tol: tuple[float, float] | None = None,
    view_names=None,
    extra=None,
    data_sha256: str | None = None,
    corners=None,
) -> CalibrationRun:
    """Hand-eye calibration of a tracked scope from paired poses, in one of paper 001's set-ups.

    Parameters
    ----------
    scope : endolab.io.calibration_inputs.ToolPoses
        ``T_tracker_scope`` per view, mm.
    camera : endolab.io.calibration_inputs.ToolPoses
        ``T_cam_grid`` per view (the pattern's pose in the camera, e.g. from ``solvePnP``), mm, in the
        same order.
    method : str, optional
        A closed form of the set-up, :data:`SETUP_METHODS` (default :data:`DEFAULT_METHODS`).
    board : endolab.io.calibration_inputs.ToolPoses, optional
        ``T_tracker_gridmarker`` per view (the board's marker), mm; required by ``tracked-board`` and
        ``moving-board``, refused by ``moving-scope``.
    setup : {"moving-scope", "tracked-board", "moving-board"}
        See the module docstring.
    tracker_sigma, camera_sigma : (float, float)
        Noise ``(translation mm, rotation rad)`` per axis of the tracked poses (both markers) and of
        the camera poses, for the Cramér-Rao bound, the outlier test and the still-body tolerance.
    still_tol : (float or None, float or None), optional
        ``(mm, deg)`` the still body may move; None (or a None entry) for ``6 sqrt(3)`` times
        ``tracker_sigma``.
    view_names : sequence of str, optional
        A name per view (e.g. its image file) for the report; the view's index by default.
    extra : mapping, optional
        More provenance for the record (e.g. the PnP residuals of views posed from images).
    data_sha256 : str, optional
        Checksum of the data the poses came from.
    corners : endolab.solvers.handeye.CornerObservations, optional
        Moving-scope only: the pattern's detected corners of each view (same order), with the camera
        model and their pixel noise. The closed form is then refined by maximum likelihood on the
        corners and the tracker poses, and the bound is that of the corners (``camera_sigma`` is not
        used).

    Returns
    -------
    CalibrationRun
        The record holds ``T_scope_cam`` (camera to scope marker) and ``T_tracker_grid``
        (moving-scope, tracked-board), ``T_gridmarker_grid`` (tracked-board, moving-board); ``bound``
        the Cramér-Rao RMS errors of both estimates for these poses.

    Raises
    ------
    InputError
        An unknown set-up or a method of another set-up; board poses missing (or given to
        moving-scope); different numbers of poses; fewer than 3 views with every pose; the still
        body moved (the message says by how much); ``corners`` for another set-up than moving-scope,
        or with another number of views.
    DegenerateInputError
        The moving body's rotations are about one axis only, or pure translations.
    ConvergenceError
        The refinement on the corners did not converge.
    """
    from ..io.calibration_files import from_results

    method = check_setup(setup, method, board is not None)
    A, C, B, idx, n = _paired(scope, camera, board)
    if corners is not None:
        if setup != "moving-scope":
            raise InputError(f"corners refine the moving-scope set-up only; got setup={setup!r}")
        if corners.n_views != n:
            raise InputError(f"corners holds {corners.n_views} views for {n} poses; give one per view")
        corners = corners.subset(idx)
    still = None
    if setup != "moving-scope":
        still = _check_still(
            A if setup == "moving-board" else B, setup, _still_tolerance(tracker_sigma, still_tol)
        )
    tn = PoseNoise(rot_sigma_rad=tracker_sigma[1], trans_sigma_mm=tracker_sigma[0])
    cn = PoseNoise(rot_sigma_rad=camera_sigma[1], trans_sigma_mm=camera_sigma[0])
    result, b = _solve(setup, method, A, C, B, tn, cn, corners)
    y_name = "T_gridmarker_grid" if setup == "moving-board" else "T_tracker_grid"
    camera_noise = (
        {"camera_sigma_mm_rad": list(map(float, camera_sigma))}
        if corners is None
        else {"pixel_sigma_px": float(corners.pixel_sigma_px)}
    )
    bound = {
        "name": "Cramer-Rao bound of the recorded poses",
        "tracker_sigma_mm_rad": list(map(float, tracker_sigma)),
        **camera_noise,
        "rmse_T_scope_cam_rot_deg": b.X_rot_rmse_deg,
        "rmse_T_scope_cam_trans_mm": b.X_trans_rmse_mm,
        f"rmse_{y_name}_rot_deg": b.Y_rot_rmse_deg,
        f"rmse_{y_name}_trans_mm": b.Y_trans_rmse_mm,
    }
    d = result.diagnostics
    res = np.asarray(d.trans_residual_mm, float)
    out = flag_outliers(res) | np.asarray(d.outlier_flags, bool)
    provenance = {
        "procedure": "hand-eye",
        "setup": setup,
        "scope_tool": scope.tool,
        **({} if board is None else {"board_tool": board.tool}),
        **({} if still is None else {"still_motion_mm_deg": list(still)}),
        "n_views": int(len(A)),
        "n_outliers": int(out.sum()),
        **dict(extra or {}),
    }
    record = from_results(result, bound=bound, extra=provenance, data_sha256=data_sha256)
    if setup == "tracked-board":  # the still board's marker: the pattern in its frame
        T_gridmarker_grid = se3.inv(se3.average_transforms(B)) @ result.T_tracker_grid
        record = dataclasses.replace(
            record, transforms={**record.transforms, "T_gridmarker_grid": T_gridmarker_grid}
        )
    names = [str(i) for i in range(n)] if view_names is None else [str(v) for v in view_names]
    labels = tuple(names[int(i)] for i in idx)
    views = _Views(labels, res, np.asarray(d.rot_residual_deg, float), out, C)
    camera_text = (
        f"camera {camera_sigma[0]:g} mm / {camera_sigma[1]:g} rad"
        if corners is None
        else f"corners {corners.pixel_sigma_px:g} px"
    )
    report = _report(setup, result, views, n, scope, board, b, y_name, still, tracker_sigma, camera_text)
    return CalibrationRun(record, result, report, bound)


@dataclasses.dataclass(frozen=True)
class _Views:
    labels: tuple
    res_mm: np.ndarray
    res_deg: np.ndarray
    out: np.ndarray
    T_cam_grid: np.ndarray


def _report(setup, result, v: _Views, n, scope, board, b, y_name, still, tracker_sigma, camera_text):
    X, d = result.T_scope_cam, result.diagnostics
    paired = f"{scope.tool} poses paired by order with camera" + (
        "" if board is None else f" and {board.tool}"
    )
    moving = "the board relative to the scope" if setup == "moving-board" else "the scope"
    summary = [
        ("set-up", f"{setup} ({_EQUATION[setup]})"),
        ("views", f"{len(v.labels)} of {n} ({paired} poses)"),
        ("method", _method_text(result)),
        ("T_scope_cam translation", "(" + ", ".join(f"{x:.2f}" for x in X[:3, 3]) + ") mm"),
        (
            "RMS consistency residual",
            f"{np.sqrt(np.mean(v.res_mm**2)):.3f} mm, {np.sqrt(np.mean(v.res_deg**2)):.3f} deg",
        ),
        (
            "Cramer-Rao bound (these poses)",
            f"T_scope_cam {b.X_rot_rmse_deg:.3f} deg, {b.X_trans_rmse_mm:.3f} mm; {y_name} "
            f"{b.Y_rot_rmse_deg:.3f} deg, {b.Y_trans_rmse_mm:.3f} mm RMS for tracker noise "
            f"{tracker_sigma[0]:g} mm / {tracker_sigma[1]:g} rad, {camera_text}",
        ),
        (
            "motion",
            f"of {moving}: largest rotation {d.max_rotation_deg:.1f} deg, axis spread "
            f"{d.axis_spread_deg:.1f} deg",
        ),
    ]
    if still is not None:
        body = "scope" if setup == "moving-board" else "board"
        summary.append((f"still {body}", f"moved at most {still[0]:.2f} mm, {still[1]:.2f} deg"))
    summary.append(
        (f"outliers (> {OUTLIER_FACTOR:g} x median residual)", f"{int(v.out.sum())} of {len(v.labels)} views")
    )
    rows = tuple(
        (lab, f"{r:.3f}", f"{a:.3f}", "outlier" if o else "")
        for lab, r, a, o in zip(v.labels, v.res_mm, v.res_deg, v.out, strict=True)
    )
    axes = v.T_cam_grid[:, 2, :3]  # the optical axis in the pattern frame: row 2 of R_cam_grid
    return CalibrationReport(
        title=f"Hand-eye calibration ({setup}, {_EQUATION[setup]}): {len(v.labels)} views, {result.method}",
        summary=tuple(summary),
        view_labels=v.labels,
        residuals=v.res_mm,
        residual_label="consistency residual (mm)",
        outliers=v.out,
        coverage_kind="direction",
        coverage_points=tuple(cone_deg(axes)),
        coverage_label="viewing direction in the pattern about the mean (deg)",
        columns=("view", "residual (mm)", "residual (deg)", "flag"),
        rows=rows,
    )


def _method_text(result) -> str:
    if getattr(result, "refined", False):
        rms = result.diagnostics.ml.reproj_rms_px
        return f"{result.method}, refined by ML on the corners ({rms:.3f} px RMS)"
    return f"{result.method} (closed form)"
