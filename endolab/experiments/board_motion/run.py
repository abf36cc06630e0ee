"""Paper 001 end to end: calibrating a tracked endoscope by moving the board (AX = BYC) or the endoscope.

The whole run (:func:`run`, :class:`Results`); the package docstring describes the experiment. The
recorded session is made by ``endolab record-dataset 001`` (:func:`~.sources.record_dataset`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import asdict, dataclass, field

import pandas as pd

from ..._validate import changed_fields
from ...camera import CameraModel
from ...errors import InputError
from .calibration import calibrate_intrinsics, pixel_sigma_from, score_trials
from .findings import comparison_table
from .params import Params, make_tracker
from .simulation import Protocol, simulate_protocol
from .sources import load_session
from .tables import (
    acquisition_time_table,
    corner_error_table,
    layout_table,
    movement_table,
    pose_time_table,
    real_data_table,
    summary_table,
    ttest_table,
)


@dataclass
class Results:
    """Everything :func:`run` computes (tables are pandas DataFrames)."""

    params: Params
    camera_rms_px: float
    camera: CameraModel
    trials: pd.DataFrame
    summary: pd.DataFrame
    ttests: pd.DataFrame
    ttests_truth: pd.DataFrame
    movement: pd.DataFrame
    real: pd.DataFrame
    comparison: pd.DataFrame
    layouts: pd.DataFrame = field(default_factory=pd.DataFrame)
    source: str = "simulate"
    protocol: Protocol | None = None
    acquisition_times: pd.DataFrame = field(default_factory=pd.DataFrame)
    pose_times: pd.DataFrame = field(default_factory=pd.DataFrame)
    corner_errors: pd.DataFrame = field(default_factory=pd.DataFrame)
    pixel_sigma_px: float = float("nan")


_ANALYSIS_FIELDS = {
    "n_trials",
    "layouts",
    "solvers",
    "axxb_method",
    "axyb_method",
    "axbyc_method",
    "scope_mount_deg",
    "eq10_distortion",
    "alpha",
    "corners",
}


def _session_params(params: Params, recorded: Params) -> Params:
    """The recording's scene parameters with the caller's analysis parameters (``corners``: the session's)."""
    changed = changed_fields(params, recorded, ignore=_ANALYSIS_FIELDS)
    if changed:
        raise InputError(
            f"the recorded session was made with other {changed} "
            f"({', '.join(f'{n}={getattr(recorded, n)!r}' for n in changed)}); pass those, or use "
            "source='simulate'"
        )
    keep = {n: getattr(params, n) for n in _ANALYSIS_FIELDS - {"corners"}}
    return dataclasses.replace(recorded, **keep)


def run(
    params: Params | None = None, source: str = "simulate", *, session=None, progress: bool = False
) -> Results:
    """The whole experiment from ``source``.

    Parameters
    ----------
    params : Params, optional
    source : {"simulate", "recorded"}
        ``"simulate"``: the protocol simulated directly (``params.n_trials`` trials, ``params.corners``).
        ``"recorded"``: the session ``session`` (default ``data/board_motion_001``): its camera
        calibration views, its first ``min(params.n_trials, 8)`` trials and evaluation sets, and the
        acquisition times from its host timestamps; its scene parameters must equal ``params``' (the
        analysis ones, solvers, methods, layouts, ``n_trials``, the marker frame's mounting
        ``scope_mount_deg``, are taken from ``params``: the session's poses are relabelled to it,
        :func:`~.calibration.mounted`).
    session : str or Path, optional
    progress : bool
        tqdm bars on the long loops.

    Returns
    -------
    Results
    """
    params = Params() if params is None else params
    if source == "simulate":
        cal = calibrate_intrinsics(params)
        proto = simulate_protocol(params, camera=cal.camera, progress=progress)
    elif source == "recorded":
        rs = load_session(session)
        params = _session_params(params, rs.params)
        cal = rs.calibrate()
        proto = rs.protocol(
            cal.camera, trials=range(min(params.n_trials, len(rs.trials))), layouts=params.layouts
        )
    else:
        raise InputError(_refusal(source))
    sigma = pixel_sigma_from(cal)
    trials = score_trials(params, proto, cal.camera, pixel_sigma_px=sigma, progress=progress)
    summary = summary_table(trials)
    tt = ttest_table(trials, params.alpha)
    tt_truth = ttest_table(trials, params.alpha, column="X_trans_err_mm")
    tracker = make_tracker(params)
    times = acquisition_time_table(proto)
    return Results(
        params,
        float(cal.rms_px),
        cal.camera,
        trials,
        summary,
        tt,
        tt_truth,
        movement_table(params, tracker),
        real_data_table(params),
        comparison_table(summary, tt, float(cal.rms_px), times),
        layout_table(params),
        source,
        proto,
        times,
        pose_time_table(proto),
        corner_error_table(proto),
        sigma,
    )


def _refusal(source) -> str:
    """Why ``source`` is refused; for ``"live"``, what a live paper-001 source still lacks."""
    msg = f"source must be 'recorded' or 'simulate'; got {source!r}"
    if source != "live":
        return msg
    return (
        f"{msg}: paper 001 has no live source yet. One would need, for each layout (1-3) and each of "
        "params.n_trials trials, a tracker polled at every capture of the endoscope-motion and "
        "board-motion acquisitions (tools of the board, the scope and the reference, as recording_scene "
        "names them), one camera frame per capture with its checkerboard corners detected, and "
        "params.n_intrinsic_views camera-calibration views; endolab drives none of that from a tracker URL "
        "and a camera for this paper. Use source='recorded' (data/board_motion_001, recorded through the "
        "NDI emulator) or source='simulate'"
    )


def params_dict(params: Params) -> dict:
    """Params as a plain dict (for figure sidecars)."""
    return asdict(params)
