"""Guided acquisition (issue 18, item 2): poses to a tip-error tolerance, guided user versus random user.

Both simulated users of :mod:`endolab.experiments.guided_acquisition` on the same seeds (each seed: a
new Polaris Spectra device, the same three first poses, the same measurement noise stream), stopping
when the predicted RMS tip error (the Cramér-Rao formula at the current ML estimate) reaches
``tolerance_mm`` or at 40 poses. Rows, one per strategy: median and 90th percentile of the poses
needed and of the achieved tip error at the stop (``|t_est - t_true|`` of ``T_scope_cam``), the
median predicted error at the stop, how many sessions reached the tolerance and on how many seeds the
strategy needed strictly fewer poses than the other; then the wall-clock time of the whole run.

``run(n_seeds, tolerance_mm)``: 20 seeds and the module's default tolerance (0.125 mm) unless given.
"""

from __future__ import annotations

import time

from endolab.experiments.guided_acquisition import TOLERANCE_MM, compare_strategies, comparison_summary


def run(n_seeds: int = 20, tolerance_mm: float = TOLERANCE_MM) -> list[dict]:
    """One row per strategy (see the module docstring), seeds ``0 .. n_seeds - 1``."""
    t0 = time.perf_counter()
    rows = compare_strategies(range(int(n_seeds)), tolerance_mm=tolerance_mm)
    elapsed = time.perf_counter() - t0
    out = []
    for r in comparison_summary(rows).to_dict("records"):
        out.append({"tolerance_mm": float(tolerance_mm), **r})
    out.append({"tolerance_mm": float(tolerance_mm), "strategy": "(run)", "wall_s": round(elapsed, 1)})
    return out
