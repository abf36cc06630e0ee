"""Paper 002 end to end: :func:`run` (acquire, measure, calibrate progressively, tabulate; the
notebook's :class:`Results`) and :func:`live_iterations` (the same, one calibration frame at a time, for
the live error monitor :class:`endolab.plotting.progressive.LiveErrorPlot`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from ... import se3
from ...errors import InputError
from .calibration import (
    Acquisition,
    DotMeasurements,
    Estimate,
    GroundTruthPoint,
    endolab_progressive,
    ground_truth_point,
    inject_outlier,
    lm_solve,
    measure_dots,
    progressive_runs,
    split_frames,
)
from .params import Params
from .sources import acquire
from .tables import (
    batch_table,
    comparison_table,
    crlb_table,
    estimate_errors,
    iteration_rows,
    jump_rule_table,
    minimum_table,
    outlier_table,
    recovery_table,
    summary,
    tolerance_table,
)


@dataclass(frozen=True, eq=False)
class Results:
    """Everything :func:`run` computes: the acquisition and its measurements, and the tables (``recovery``:
    :func:`~.tables.recovery_table`, ``jump_rule``: :func:`~.tables.jump_rule_table`)."""

    params: Params
    acquisition: Acquisition
    dots: DotMeasurements
    ground_truth: GroundTruthPoint
    runs: dict
    iterations: pd.DataFrame
    minimum: pd.DataFrame
    outlier: pd.DataFrame
    batch: pd.DataFrame
    crlb: pd.DataFrame
    tolerance: pd.DataFrame
    comparison: pd.DataFrame
    summary: dict
    recovery: pd.DataFrame
    jump_rule: pd.DataFrame


def run(
    params: Params | None = None,
    source: str = "recorded",
    *,
    session=None,
    progress: bool = False,
    acquisition: Acquisition | None = None,
) -> Results:
    """Paper 002 end to end: acquire, measure the dots, probe the ground truth, run every progressive
    variant, and build the tables.

    Parameters
    ----------
    params : Params, optional
        Default ``Params()``.
    source : {"recorded", "simulate", "live"}
        See :func:`~.sources.acquire`.
    session : path, optional
        Session folder for ``"recorded"`` (default ``data/progressive_002``).
    progress : bool
        ``"live"``: a tqdm bar over the emulator's polls.
    acquisition : Acquisition, optional
        Use this acquisition instead of ``source``.

    Returns
    -------
    Results
    """
    params = Params() if params is None else params
    acq = acquire(params, source, session=session, progress=progress) if acquisition is None else acquisition
    dots, gt = measure_dots(acq, params), ground_truth_point(acq)
    runs = progressive_runs(acq, dots, params, gt)
    it = iteration_rows(runs, acq, dots, gt, params)
    mn, out = minimum_table(it), outlier_table(it, params)
    return Results(
        params,
        acq,
        dots,
        gt,
        runs,
        it,
        mn,
        out,
        batch_table(runs, acq, dots, gt, params),
        crlb_table(it, acq, dots, params),
        tolerance_table(it),
        comparison_table(mn, out),
        summary(acq, dots, gt),
        recovery_table(it, out, params),
        jump_rule_table(it, params),
    )


def live_iterations(
    params: Params,
    source: str = "recorded",
    *,
    session=None,
    variant: str = "endolab_robust",
    acq: Acquisition | None = None,
):
    """Yield one dict per iteration as frames arrive (for ``plotting.progressive.LiveErrorPlot``).

    Each calibration frame is taken from the source in turn (a replayed session, the simulator, or the
    emulator), added to the progressive calibrator, and its errors are yielded with ``stop`` set when
    both tolerances are met.

    Parameters
    ----------
    params : Params
    source : {"recorded", "simulate", "live"}
        See :func:`~.sources.acquire` (not used when ``acq`` is given).
    session : path, optional
        Session folder for ``"recorded"``.
    variant : {"endolab_robust", "paper"}
        The progressive scheme (with the injected outlier).
    acq : Acquisition, optional
        Use this acquisition instead of ``source``.

    Yields
    ------
    dict
        ``iteration``, :data:`~.tables.ERROR_COLUMNS` and ``stop`` (both tolerances met).
    """
    acq = acquire(params, source, session=session) if acq is None else acq
    dots, gt = measure_dots(acq, params), ground_truth_point(acq)
    _, cal = split_frames(params)
    T = inject_outlier(acq.T_tracker_scope[cal], params)
    if variant == "endolab_robust":
        ests = endolab_progressive(T, dots.p_left_mm[cal])
        step = ests.__getitem__
    elif variant == "paper":
        state = {"x": None}

        def step(i):
            if i + 1 < 3:
                return None
            state["x"] = lm_solve(
                T[: i + 1], dots.p_left_mm[cal][: i + 1], np.zeros(9) if state["x"] is None else state["x"]
            )
            x = state["x"]
            return Estimate(se3.from_R_t(se3.exp_so3(x[:3]), x[3:6]), x[6:].copy())
    else:
        raise InputError(f"variant must be 'endolab_robust' or 'paper'; got {variant!r}")
    for i in range(len(cal)):
        e = estimate_errors(step(i), acq, dots, gt, params)
        yield {
            "iteration": i + 1,
            **e,
            "stop": bool(
                e["forward_error_mm"] <= params.tolerance_mm and e["backward_error_px"] <= params.tolerance_px
            ),
        }
