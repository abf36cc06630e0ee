"""Paper 001 end to end: calibrating a tracked endoscope by moving the board (AX = BYC) or the endoscope.

The whole run (:func:`run`, :class:`Results`); the package docstring describes the experiment. The
recorded session is made by ``endolab record-dataset 001`` (:func:`~.sources.record_dataset`); a live
run records one layout from a tracker and a camera (:func:`~.live.acquire_live`) into a session read
back the same way.
"""

from __future__ import annotations

import dataclasses
import inspect
from dataclasses import asdict, dataclass, field

import pandas as pd

from ..._validate import changed_fields
from ...camera import CameraModel
from ...errors import InputError
from .calibration import calibrate_intrinsics, pixel_sigma_from, score_trials
from .findings import comparison_table
from .live import acquire_live, live_params
from .params import LAYOUTS, Params, make_tracker
from .simulation import Protocol, simulate_protocol
from .sources import RecordedSession, load_session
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

SOURCES = ("recorded", "live", "simulate")
"""The sources :func:`run` takes."""


@dataclass
class Results:
    """Everything :func:`run` computes (tables are pandas DataFrames).

    ``solutions``: ``(layout, trial, solver, method) -> (T_scope_cam, T_gridmarker_grid)`` (mm) of every
    solve, in the marker frame of the solver's mounting (a live run: the tracker's own). ``session``:
    the session folder read (``"recorded"``, ``"live"``), else ``""``. ``movement`` is simulated (Fig. 4's
    mechanism): of the run's layouts, and of the paper's three for a live run of one.
    """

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
    solutions: dict = field(default_factory=dict)
    session: str = ""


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
    params: Params | None = None,
    source: str = "simulate",
    *,
    session=None,
    progress: bool = False,
    live: dict | None = None,
) -> Results:
    """The whole experiment from ``source``.

    Parameters
    ----------
    params : Params, optional
    source : {"simulate", "recorded", "live"}
        ``"simulate"``: the protocol simulated directly (``params.n_trials`` trials, ``params.corners``).
        ``"recorded"``: the session ``session`` (default ``data/board_motion_001``): its camera
        calibration views, its first ``min(params.n_trials, 8)`` trials and evaluation sets, and the
        acquisition times from its host timestamps; its scene parameters must equal ``params``' (the
        analysis ones, solvers, methods, layouts, ``n_trials``, the marker frame's mounting
        ``scope_mount_deg``, are taken from ``params``: the session's poses are relabelled to it,
        :func:`~.calibration.mounted`). ``session`` may also be a live session (below): it is analysed
        with its own layout and counts, the analysis fields from ``params``.
        ``"live"``: one layout recorded now from a tracker and a camera, ``live`` passed to
        :func:`~.live.acquire_live` (``tracker``: a URL or a tracker source, ``tools``, ``tool_names``,
        ``camera``: an index, file or URL, ``camera_options``, ``layout``, ``out``, ``trigger``,
        ``feedback``, ``still``, ``timeout_s``; :func:`~.live_emulated.emulated_live` gives those of the
        NDI emulator and a rendered video), then read back as ``"recorded"`` reads a session. Several
        layouts in one live run are not supported.
    session : str or Path, optional
        ``"recorded"`` only.
    progress : bool
        tqdm bars on the long loops.
    live : dict, optional
        ``"live"`` only: the keywords of :func:`~.live.acquire_live`.

    Returns
    -------
    Results
    """
    params = Params() if params is None else params
    if source not in SOURCES:
        raise InputError(f"source must be one of {list(SOURCES)}; got {source!r}")
    if live is not None and source != "live":
        raise InputError(f"live= is for source='live'; got source={source!r}")
    if session is not None and source != "recorded":
        raise InputError(f"session= is for source='recorded'; got source={source!r}")
    if source == "simulate":
        cal = calibrate_intrinsics(params)
        proto = simulate_protocol(params, camera=cal.camera, progress=progress)
    else:
        if source == "live":
            session = acquire_live(params, **_live_options(live))
        rs = load_session(session)
        params = _recording_params(params, rs)
        cal = rs.calibrate()
        proto = rs.protocol(
            cal.camera, trials=range(min(params.n_trials, len(rs.trials))), layouts=params.layouts
        )
    sigma = pixel_sigma_from(cal)
    solutions = {}
    trials = score_trials(
        params, proto, cal.camera, pixel_sigma_px=sigma, progress=progress, solutions=solutions
    )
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
        movement_table(_mechanism_params(params, source), tracker),
        real_data_table(params),
        comparison_table(summary, tt, float(cal.rms_px), times),
        layout_table(params),
        source,
        proto,
        times,
        pose_time_table(proto),
        corner_error_table(proto),
        sigma,
        solutions,
        "" if source == "simulate" else str(rs.path),
    )


def _mechanism_params(params: Params, source: str) -> Params:
    """The parameters of the simulated mechanism of Fig. 4 (:func:`~.tables.movement_table`): the run's;
    for a live run of one layout, the paper's three layouts all the same (the table is simulated)."""
    return dataclasses.replace(params, layouts=tuple(LAYOUTS)) if source == "live" else params


def _recording_params(params: Params, rs: RecordedSession) -> Params:
    """The parameters a session is analysed with: a scripted recording's checked against ``params``
    (:func:`_session_params`); a live session's own, with ``params``' analysis fields but its layout."""
    if rs.live is None:
        return _session_params(params, rs.params)
    keep = {n: getattr(params, n) for n in _ANALYSIS_FIELDS - {"corners", "layouts"}}
    return live_params(dataclasses.replace(rs.params, **keep), rs.live["layout"])


def _live_options(live) -> dict:
    """``live`` checked: a dict of :func:`~.live.acquire_live`'s keywords."""
    allowed = [p for p in inspect.signature(acquire_live).parameters if p != "params"]
    if not isinstance(live, dict):
        raise InputError(
            f"source='live' needs live={{...}}: the tracker (URL or source), the camera, out and the "
            f"other keywords of acquire_live {allowed}; got {live!r}"
        )
    unknown = sorted(set(live) - set(allowed))
    if unknown:
        raise InputError(f"live has unknown keys {unknown}; use {allowed}")
    return live


def params_dict(params: Params) -> dict:
    """Params as a plain dict (for figure sidecars)."""
    return asdict(params)
