"""Paper 002's Monte-Carlo study: re-simulations over seeds (trial function, factory, and converters
from the stored rows back to the experiment's tables).

Seeding: as every experiment's study (:mod:`endolab.studies.trials`).

Paper 002 (:mod:`endolab.experiments.progressive`)
    :func:`progressive_tolerance_trial` -- one re-simulation (``simulate_acquisition`` on the study's
    rig, then ``run``): the minimum and outlier errors of every variant and the frames each needs to
    reach the tolerance; :func:`progressive_repeat_table` gives the repeats' frame (one row per trial
    and variant), :func:`progressive_tolerance_table` the frames to tolerance. :func:`repeat_table` is
    the study run in this process (:func:`endolab.studies.run_in_process`), the direct route.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import pandas as pd

from ..._validate import changed_fields
from ...errors import DetectionError, InputError
from ...studies import Study, run_in_process
from ...studies.trials import (
    SEP,
    default_trials,
    experiment_seed,
    master_seed,
    ok_rows,
    plain_result,
    split_columns,
    stored_value,
)
from ..fidelity import agree
from .calibration import (
    board_corners,
    calibrate_rig,
    dots_found,
    ground_truth_point,
    measure_dots,
    progressive_runs,
    subset_views,
)
from .params import (
    PUBLISHED,
    TRACKER_FRAME_S,
    WEBCAM_CALIBRATION_RMS_ALL_PX,
    ErrorSources,
    Params,
)
from .run import run
from .simulation import board_views, corner_noise
from .sources import simulate_acquisition
from .tables import iteration_rows, minimum_table, summary

__all__ = [
    "progressive_tolerance_trial",
    "progressive_repeat_table",
    "progressive_tolerance_table",
    "progressive_tolerance_study",
    "repeat_table",
    "ErrorSetting",
    "ERROR_SETTINGS",
    "FAST_ERROR_SETTINGS",
    "FAST_ERROR_ITERATIONS",
    "error_setting",
    "world_seed",
    "error_source_trial",
    "error_source_study",
    "error_source_table",
    "error_source_summary",
]


@lru_cache(maxsize=2)
def _rig(params: Params):
    board, left, right = board_views(params)
    return calibrate_rig(board, board_corners(board, left, right))


_REPEAT_COLUMNS = ("forward_error_mm", "backward_error_px")


def progressive_tolerance_trial(params: dict, seed) -> dict:
    """One paper 002 re-simulation: the repeats' row of every variant, and frames to tolerance.

    Parameters (grid): ``cone_angle_deg`` (full aperture of the scope's cone, deg; paper 60),
    optionally ``tolerance_mm`` and ``tolerance_px`` (the operator's tolerances, default 2 and 2) and
    ``n_iterations`` (calibration frames, default the paper's 60; the 10 test frames are added). The
    acquisition is ``simulate_acquisition`` of ``Params(seed=experiment_seed)`` on the stereo rig
    calibrated from the study's seed.

    Returns ``experiment_seed``, ``variants`` (their order, comma-separated) and per variant ``v`` (with
    the injected outlier, and ``v_clean`` without): ``minimum_table``'s columns and the outlier
    iteration's ``forward_error_mm`` / ``backward_error_px`` as ``q__v``, and ``frames_to_tol__v`` (the
    first iteration meeting both tolerances, NaN if none).
    """
    s, master = experiment_seed(seed), master_seed(seed)
    changes = {"seed": s, "cone_angle_deg": float(params.get("cone_angle_deg", Params().cone_angle_deg))}
    for k in ("tolerance_mm", "tolerance_px"):
        if k in params:
            changes[k] = float(params[k])
    if "n_iterations" in params:
        n = int(params["n_iterations"])
        changes.update(n_iterations=n, n_frames=n + Params().n_test_frames)
    p = dataclasses.replace(Params(), **changes)
    r = run(p, acquisition=simulate_acquisition(p, rig=_rig(Params(seed=master))))
    m = r.minimum.merge(r.outlier[["variant", *_REPEAT_COLUMNS]], on="variant", how="left")
    out = {"experiment_seed": s, "variants": ",".join(m.variant)}
    for rec in m.to_dict("records"):
        v = rec.pop("variant")
        out.update({f"{q}{SEP}{v}": plain_result(x) for q, x in rec.items()})
    for v, g in r.iterations.groupby("variant", sort=False):
        hit = g[g.meets_tolerance]
        out[f"frames_to_tol{SEP}{v}"] = float(hit.n_frames.min()) if len(hit) else math.nan
    return out


def _variant_rows(results: pd.DataFrame, what: str, columns) -> list[dict]:
    df = ok_rows(results, what)
    groups = split_columns(df.columns, 1)
    rows = []
    for rec in df.to_dict("records"):
        for v in str(rec["variants"]).split(","):
            cols = groups.get((v,), {})
            rows.append(
                {
                    "variant": v,
                    **{q: stored_value(rec[cols[q]]) for q in columns(cols)},
                    "seed": int(rec["experiment_seed"]),
                    "trial": int(rec["trial_index"]),
                }
            )
    return rows


def progressive_repeat_table(results: pd.DataFrame) -> pd.DataFrame:
    """The rows of a :func:`progressive_tolerance_study` as the repeats' frame: one row per (trial,
    variant), ``minimum_table``'s columns, the outlier iteration's errors and ``seed`` (the trial's
    ``experiment_seed``)."""
    rows = _variant_rows(
        results, "progressive_repeat_table", lambda cols: [q for q in cols if q != "frames_to_tol"]
    )
    out = pd.DataFrame(rows).drop(columns="trial")
    for c in ("at_iteration_fwd", "at_iteration_bwd"):
        if c in out and out[c].notna().all():
            out[c] = out[c].astype(np.int64)
    return out


def progressive_tolerance_table(results: pd.DataFrame) -> pd.DataFrame:
    """Frames each variant needed to meet both tolerances, per trial: ``variant``, ``frames_to_tol``
    (NaN: never within the run), ``seed``, ``trial``."""
    return pd.DataFrame(
        _variant_rows(
            results, "progressive_tolerance_table", lambda cols: [q for q in cols if q == "frames_to_tol"]
        )
    )


def progressive_tolerance_study(
    fast: bool = False,
    *,
    seed: int = 2019,
    trials: int | None = None,
    cone_angles_deg=None,
    tolerance_mm: float = 2.0,
    tolerance_px: float = 2.0,
    n_iterations: int | None = None,
) -> Study:
    """Paper 002: re-simulations over seeds (``trials``, default 2 in FAST mode, 20 otherwise) at each
    cone angle (60 deg in FAST mode, 30/45/60 otherwise): minimum errors, outlier, frames to tolerance.

    ``n_iterations`` (calibration frames; None: the paper's 60, and the grid does not name it) sets a
    shorter or longer run."""
    cones = cone_angles_deg or ((60.0,) if fast else (30.0, 45.0, 60.0))
    grid = {
        "cone_angle_deg": [float(c) for c in cones],
        "tolerance_mm": float(tolerance_mm),
        "tolerance_px": float(tolerance_px),
    }
    if n_iterations is not None:
        grid["n_iterations"] = int(n_iterations)
    return Study(
        "paper002-tolerance",
        progressive_tolerance_trial,
        grid,
        trials=default_trials(trials, 2 if fast else 20),
        seed=seed,
        description="paper 002: minimum errors and frames to tolerance of the progressive schemes over seeds",
    )


_STUDY_FIELDS = ("seed", "cone_angle_deg", "tolerance_mm", "tolerance_px", "n_iterations", "n_frames")


def repeat_table(params: Params, trials: int) -> pd.DataFrame:
    """Re-simulate ``trials`` times (same rig): how the minimum error and its iteration scatter.

    The study :func:`progressive_tolerance_study` seeded with ``params.seed`` at ``params``' cone angle,
    tolerances and number of iterations, run in this process (:func:`endolab.studies.run_in_process`),
    then :func:`progressive_repeat_table`: exactly what a cluster run of that study gives. Each trial
    simulates ``Params(seed=experiment_seed)`` with those changes on the stereo rig calibrated from
    ``params.seed``.

    Parameters
    ----------
    params : Params
        Only ``seed``, ``cone_angle_deg``, ``tolerance_mm``, ``tolerance_px`` and ``n_iterations`` may
        differ from the defaults (the trial simulates the defaults otherwise).
    trials : int
        Re-simulations.

    Returns
    -------
    pandas.DataFrame
        One row per (trial, variant) of :func:`~.tables.minimum_table` plus the outlier iteration's
        errors and ``seed`` (the trial's ``experiment_seed``).

    Raises
    ------
    InputError
        ``params`` changes a field the study cannot vary.
    """
    if not isinstance(params, Params):
        raise InputError(f"params must be a progressive.Params; got {type(params).__name__}")
    fixed = changed_fields(params, Params(), ignore=_STUDY_FIELDS)
    if fixed:
        raise InputError(
            f"params: the repeats vary only {list(_STUDY_FIELDS[:5])}; {fixed} differ from the defaults"
        )
    study = progressive_tolerance_study(
        seed=params.seed,
        trials=trials,
        cone_angles_deg=(params.cone_angle_deg,),
        tolerance_mm=params.tolerance_mm,
        tolerance_px=params.tolerance_px,
        n_iterations=None if params.n_iterations == Params().n_iterations else params.n_iterations,
    )
    return progressive_repeat_table(run_in_process(study))


# ---- the error sources the idealised simulation leaves out: one at a time and combined ------------


@dataclass(frozen=True)
class ErrorSetting:
    """One point of the error-source sweep: which sources are on, at what values.

    Attributes
    ----------
    name : str
        Short label (the study's grid value).
    kind : {"alone", "combination"}
        One source (or one source's level) against today's idealised simulation, or several.
    group : str
        The source swept alone (``"landing"``, ``"stereo"``, ``"sync"``, ``"blob"``, ``"none"``), or
        ``"combination"``.
    errors : dict
        :class:`~.params.ErrorSources` fields that differ from :meth:`ErrorSources.none`.
    params : dict
        :class:`~.params.Params` fields that differ from the defaults (the protocol's scope motion).
    note : str
        The values and their source.
    """

    name: str
    kind: str
    group: str
    errors: dict
    params: dict
    note: str

    def error_sources(self) -> ErrorSources:
        """The :class:`~.params.ErrorSources` of this setting."""
        return dataclasses.replace(ErrorSources.none(), **self.errors)

    @property
    def n_sources(self) -> int:
        """How many of the four sources (landing, stereo, sync, blob) are on."""
        on = {g for g, fields in _SOURCE_FIELDS.items() if any(self.errors.get(f) for f in fields)}
        return len(on)


_SOURCE_FIELDS = {
    "landing": ("landing_mm",),
    "stereo": ("corner_sigma_px",),
    "sync": ("sync_offset_s", "sync_jitter_s"),
    "blob": ("defocus_sigma_px", "specular_dn"),
}

_DEFAULTS = {f.name: getattr(ErrorSources(), f.name) for f in dataclasses.fields(ErrorSources)}
_DEFAULTS_ON = {k: v for k, v in _DEFAULTS.items() if v != getattr(ErrorSources.none(), k)}
_MOVING = {"dwell_s": 0.0, "move_s": 1.0}  # the scope moves through its views at capture (same pace)
_GLARE = {"specular_dn": 150.0, "specular_exponent": 200.0}
_UPPER = {
    "landing_mm": 1.0,
    "corner_sigma_px": WEBCAM_CALIBRATION_RMS_ALL_PX / math.sqrt(2.0),
    "sync_offset_s": 0.3,
    "sync_jitter_s": TRACKER_FRAME_S,
    "defocus_sigma_px": 2.0,
    **_GLARE,
}


def _without(group: str) -> dict:
    fields = _SOURCE_FIELDS[group] + (("specular_exponent",) if group == "blob" else ())
    return {k: v for k, v in _UPPER.items() if k not in fields}


ERROR_SETTINGS = (
    ErrorSetting("none", "alone", "none", {}, {}, "today's idealised simulation (the recorded session's)"),
    ErrorSetting(
        "landing 0.5 mm", "alone", "landing", {"landing_mm": 0.5}, {}, "uniform on the dot (default)"
    ),
    ErrorSetting(
        "landing 0.5 mm gauss",
        "alone",
        "landing",
        {"landing_mm": 0.5, "landing_distribution": "gaussian"},
        {},
        "Gaussian, 0.5 mm per axis: beyond the dot a third of the time",
    ),
    ErrorSetting(
        "landing 1 mm", "alone", "landing", {"landing_mm": 1.0}, {}, "uniform within a dot diameter"
    ),
    ErrorSetting("landing 2 mm", "alone", "landing", {"landing_mm": 2.0}, {}, "uniform within two diameters"),
    ErrorSetting(
        "stereo 0.30 px",
        "alone",
        "stereo",
        {"corner_sigma_px": _DEFAULTS["corner_sigma_px"]},
        {},
        "corner noise of the real webcam's calibration RMS (default)",
    ),
    ErrorSetting(
        "stereo 1.41 px",
        "alone",
        "stereo",
        {"corner_sigma_px": _UPPER["corner_sigma_px"]},
        {},
        "the same webcam's RMS with its two flagged views",
    ),
    ErrorSetting(
        "sync 1 frame",
        "alone",
        "sync",
        {"sync_jitter_s": TRACKER_FRAME_S},
        {},
        "pose = the tracker's latest frame (default)",
    ),
    ErrorSetting(
        "sync 0.1 s",
        "alone",
        "sync",
        {"sync_offset_s": 0.1, "sync_jitter_s": TRACKER_FRAME_S},
        {},
        "image 100 ms after its pose, scope held",
    ),
    ErrorSetting(
        "sync 0.3 s",
        "alone",
        "sync",
        {"sync_offset_s": 0.3, "sync_jitter_s": TRACKER_FRAME_S},
        {},
        "300 ms: past the half-dwell, into the transit",
    ),
    ErrorSetting(
        "sync 1 frame, moving",
        "alone",
        "sync",
        {"sync_jitter_s": TRACKER_FRAME_S},
        _MOVING,
        "scope not held at capture (dwell 0, 1 s per view)",
    ),
    ErrorSetting("defocus 2 px", "alone", "blob", {"defocus_sigma_px": 2.0}, {}, "unknown to the detector"),
    ErrorSetting(
        "sheen 150 DN",
        "alone",
        "blob",
        {"specular_dn": 150.0, "specular_exponent": 20.0},
        {},
        "broad highlight (exponent 20)",
    ),
    ErrorSetting("glare 150 DN", "alone", "blob", dict(_GLARE), {}, "compact highlight (exponent 200)"),
    ErrorSetting(
        "defaults",
        "combination",
        "combination",
        dict(_DEFAULTS_ON),
        {},
        "every source at its sourced default",
    ),
    ErrorSetting(
        "defaults, moving",
        "combination",
        "combination",
        dict(_DEFAULTS_ON),
        _MOVING,
        "the defaults, scope not held at capture",
    ),
    ErrorSetting("upper", "combination", "combination", dict(_UPPER), {}, "every source at its upper level"),
    *(
        ErrorSetting(f"upper without {g}", "combination", "combination", _without(g), {}, f"upper, {g} off")
        for g in _SOURCE_FIELDS
    ),
)
"""The sweep's settings (each source alone at physically motivated levels, then combined); none is
chosen to reach a published number, and none is adopted. ``"defaults"`` has every
:class:`~.params.ErrorSources` default; ``"upper"`` every source at the top of its range (landing within
a dot diameter, the webcam's 1.41 px calibration, 300 ms ("up to a few hundred milliseconds", PLUS), 2 px
defocus and a compact glare)."""

FAST_ERROR_SETTINGS = ("none", "defaults", "upper")
"""The settings of a FAST run (one world each)."""

FAST_ERROR_ITERATIONS = 20
"""Calibration frames of a FAST run's sessions (the paper's 60 otherwise)."""

_SWEEP_VARIANTS = ("paper_clean", "paper_recovery")
_SWEEP_SUMMARY = ("probe_error_mm", "stereo_rms_px", "sigma_px", "dot_error_centroid_rms_px")


def error_setting(name: str) -> ErrorSetting:
    """The :data:`ERROR_SETTINGS` entry ``name``."""
    for s in ERROR_SETTINGS:
        if s.name == name:
            return s
    raise InputError(f"setting must be one of {[s.name for s in ERROR_SETTINGS]}; got {name!r}")


def world_seed(master: int, world: int) -> int:
    """The seed of world ``world`` of a sweep seeded ``master``: world 0 is ``master`` itself (the
    notebook's and the recorded session's world), the others from ``SeedSequence([master, world])``."""
    if world == 0:
        return int(master)
    return int(np.random.SeedSequence([int(master), int(world)]).generate_state(1)[0])


@lru_cache(maxsize=8)
def _board(params: Params):
    board, left, right = board_views(params)
    return board, board_corners(board, left, right)


def error_source_trial(params: dict, seed) -> dict:
    """One simulated session of the error-source sweep: the clean paper scheme's and the paper's recovery
    (with the injected outlier) minimum errors, and the session's error budget.

    Parameters (grid): ``setting`` (a name of :data:`ERROR_SETTINGS`) and ``world`` (0, 1, ...: the
    scene's seed, :func:`world_seed` of the study's master seed, so that every setting sees the same
    worlds), optionally ``n_iterations`` (calibration frames; default the paper's 60). The stereo rig is
    calibrated from the world's rendered checkerboard corners with the setting's corner noise.

    Returns ``experiment_seed``, per variant ``v`` (``paper_clean``, ``paper_recovery``)
    ``minimum_table``'s columns as ``q__v``, ``n_dropped`` (frames the recovery
    dropped), ``n_views_lost`` (views whose dot was not found, discarded by
    :func:`~.calibration.subset_views`) and the session's ``summary`` terms (probe error, stereo RMS,
    pixel noise, dot error).
    """
    setting = error_setting(str(params["setting"]))
    s = world_seed(master_seed(seed), int(params["world"]))
    p = dataclasses.replace(Params(), seed=s, **setting.params)
    if "n_iterations" in params:
        n = int(params["n_iterations"])
        p = dataclasses.replace(p, n_iterations=n, n_frames=n + p.n_test_frames)
    errors = setting.error_sources()
    board, views = _board(dataclasses.replace(Params(), seed=s))
    rig = calibrate_rig(board, corner_noise(views, p, errors))
    acq = simulate_acquisition(p, rig=rig, errors=errors)
    try:
        dots, n_lost = measure_dots(acq, p), 0
    except DetectionError:  # a view without a dot (a glare over it): the operator discards it
        found = dots_found(acq, p)
        acq, p = subset_views(acq, found, p)
        dots, n_lost = measure_dots(acq, p), int((~found).sum())
    gt = ground_truth_point(acq)
    runs = progressive_runs(acq, dots, p, gt, variants=_SWEEP_VARIANTS)
    it = iteration_rows(runs, acq, dots, gt, p)
    out = {"experiment_seed": s, "n_views_lost": n_lost}
    for rec in minimum_table(it).to_dict("records"):
        v = rec.pop("variant")
        out.update({f"{q}{SEP}{v}": plain_result(x) for q, x in rec.items()})
    out["n_dropped"] = int(it[it.variant == "paper_recovery"].n_flagged.iloc[-1])
    sm = summary(acq, dots, gt)
    out.update({k: plain_result(float(sm[k])) for k in _SWEEP_SUMMARY})
    return out


def error_source_study(
    fast: bool = False,
    *,
    seed: int = 2019,
    worlds: int | None = None,
    settings=None,
    n_iterations: int | None = None,
) -> Study:
    """Paper 002: the error sources of :data:`ERROR_SETTINGS` (FAST: :data:`FAST_ERROR_SETTINGS`), each
    on ``worlds`` simulated sessions (default 1 in FAST mode, 5 otherwise; world 0 is ``seed``'s) of
    ``n_iterations`` calibration frames (default the paper's 60; FAST :data:`FAST_ERROR_ITERATIONS`)."""
    names = list(settings or (FAST_ERROR_SETTINGS if fast else [s.name for s in ERROR_SETTINGS]))
    for n in names:
        error_setting(n)
    grid = {"setting": names, "world": list(range(int(default_trials(worlds, 1 if fast else 5))))}
    n_it = FAST_ERROR_ITERATIONS if fast and n_iterations is None else n_iterations
    if n_it is not None:
        grid["n_iterations"] = int(n_it)
    return Study(
        "paper002-error-sources",
        error_source_trial,
        grid,
        trials=1,
        seed=seed,
        description="paper 002: the forward-error floor with the unmodelled error sources, alone, combined",
    )


def error_source_table(results: pd.DataFrame) -> pd.DataFrame:
    """The rows of an :func:`error_source_study`, one per (setting, world): ``setting``, ``world``,
    ``seed``, per variant ``v`` the minimum errors as ``<q>_<v>`` (``min_forward_error_mm_paper_recovery``,
    ...), ``n_dropped`` and the error budget."""
    df = ok_rows(results, "error_source_table")
    groups = split_columns(df.columns, 1)
    rows = []
    for rec in df.to_dict("records"):
        row = {"setting": rec["setting"], "world": int(rec["world"]), "seed": int(rec["experiment_seed"])}
        for (v,), cols in groups.items():
            row.update({f"{q}_{v}": stored_value(rec[c]) for q, c in cols.items()})
        row["n_dropped"], row["n_views_lost"] = int(rec["n_dropped"]), int(rec["n_views_lost"])
        row.update({k: stored_value(rec[k]) for k in _SWEEP_SUMMARY})
        rows.append(row)
    return pd.DataFrame(rows)


def error_source_summary(table: pd.DataFrame) -> pd.DataFrame:
    """Per setting (in :data:`ERROR_SETTINGS`' order): the forward-error floor over the worlds -- the
    minimum forward error of the paper's scheme without the outlier (``paper_clean``; the paper's recovery
    returns to it once it drops the outlier), its mean, sd, range and iteration (median) -- the final
    (iteration 60) and backward errors, the paper's recovery with the injected outlier (its minimum, the
    frames it dropped), the error budget, the ratio of the mean floor to the paper's 1.32 mm, and whether
    they agree by the fidelity rule (:func:`endolab.experiments.fidelity.agree`) or the floor reaches it."""
    if not isinstance(table, pd.DataFrame) or "setting" not in table:
        raise InputError("error_source_summary takes error_source_table(rows)")
    paper = PUBLISHED["min_forward_error_mm"]
    rows = []
    for s in ERROR_SETTINGS:
        g = table[table.setting == s.name]
        if g.empty:
            continue
        f = g["min_forward_error_mm_paper_clean"]
        m = float(f.mean())
        rows.append(
            {
                "setting": s.name,
                "kind": s.kind,
                "group": s.group,
                "n_sources": s.n_sources,
                "note": s.note,
                "worlds": len(g),
                "min_forward_mm": m,
                "min_forward_sd_mm": float(f.std(ddof=1)) if len(g) > 1 else np.nan,
                "min_forward_lo_mm": float(f.min()),
                "min_forward_hi_mm": float(f.max()),
                "at_iteration_median": float(g["at_iteration_fwd_paper_clean"].median()),
                "final_forward_mm": float(g["final_forward_error_mm_paper_clean"].mean()),
                "min_backward_px": float(g["min_backward_error_px_paper_clean"].mean()),
                "recovery_min_forward_mm": float(g["min_forward_error_mm_paper_recovery"].mean()),
                "recovery_dropped": float(g["n_dropped"].mean()),
                "views_lost": float(g["n_views_lost"].mean()),
                **{k: float(g[k].mean()) for k in _SWEEP_SUMMARY},
                "ratio_to_paper": m / paper,
                "agrees_with_paper": bool(agree(paper, m)),
                "reaches_paper": bool(m >= paper),
            }
        )
    return pd.DataFrame(rows)
