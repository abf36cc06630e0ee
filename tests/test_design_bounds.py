"""The design study (notebook 40) with both references: the bound for independent poses and the ML
solver's covariance under the shared systematic field, with that field's Cramér-Rao floor.

* a trial reports all three, the floor at most the sandwich (the CRLB of the correlated model bounds
  every unbiased solver, the ML one included);
* ``bound_comparison`` computes the RMS error, its sampling interval and the ``below_*`` flags from the
  trial rows (checked on rows whose answer is known);
* the figure draws the shared-error reference dotted beside the dashed bound.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from endolab.errors import InputError
from endolab.experiments.design import (
    NOMINAL,
    bound_comparison,
    design_panels,
    design_summary,
    handeye_design_trial,
)
from endolab.studies import trial_seed


def test_a_trial_reports_both_references():
    row = handeye_design_trial(dict(NOMINAL), trial_seed(40, 0, 0))
    for key in ("crlb_tip_mm", "sandwich_tip_mm", "crlb_tip_mm_correlated", "sandwich_rot_deg"):
        assert 0.02 < row[key] < 2.0, key
    assert row["crlb_tip_mm_correlated"] <= row["sandwich_tip_mm"] * (1 + 1e-9)
    assert row["crlb_rot_deg_correlated"] <= row["sandwich_rot_deg"] * (1 + 1e-9)


def _rows(errors: np.ndarray, crlb: float, sandwich: float, floor: float, **point) -> pd.DataFrame:
    """Trial rows at one grid point: every solver with the tip errors ``errors``, the given references."""
    row = {**NOMINAL, **point, "status": "ok", "crlb_rot_deg": 0.1, "axis_spread_deg": 70.0}
    row.update(
        max_rotation_deg=60.0, crlb_tip_mm=crlb, sandwich_tip_mm=sandwich, crlb_tip_mm_correlated=floor
    )
    for s in ("closed", "ml", "robust"):
        row.update({f"rot_err_deg_{s}": 0.1, f"failed_{s}": False})
    return pd.DataFrame(
        [{**row, **{f"tip_err_mm_{s}": e for s in ("closed", "ml", "robust")}} for e in errors]
    )


def test_bound_comparison_flags_a_reference_the_errors_beat():
    e = np.random.default_rng(0).rayleigh(0.1, 400)  # RMS 0.1 * sqrt(2)
    rms = math.sqrt(np.mean(e**2))
    results = pd.concat(
        [
            _rows(e, crlb=0.2, sandwich=0.14, floor=0.13, n_poses=10),  # beats the first only
            _rows(e, crlb=0.1, sandwich=0.1, floor=0.09, n_poses=20),  # above all three
        ]
    )
    c = bound_comparison(results).set_index("n_poses")
    assert c.loc[10, "tip_rmse_mm"] == pytest.approx(rms)
    assert c.loc[10, "tip_rmse_lo_mm"] < rms < c.loc[10, "tip_rmse_hi_mm"] < 0.2
    assert c.loc[10, "ratio_independent"] == pytest.approx(rms / 0.2)
    assert c.loc[10, ["below_independent", "below_sandwich", "below_floor"]].tolist() == [True, False, False]
    assert not c.loc[20, ["below_independent", "below_sandwich", "below_floor"]].any()
    summary = design_summary(results)  # the summary keeps the new columns beside the old ones
    assert {"sandwich_tip_mm", "crlb_tip_mm_correlated"} <= set(summary.columns)
    with pytest.raises(InputError, match="correlated bounds"):
        bound_comparison(results.drop(columns="sandwich_tip_mm"))


def test_the_figure_draws_the_shared_error_reference_dotted():
    import matplotlib

    matplotlib.use("Agg")
    from endolab.plotting.studies import plot_design_study

    grid = [(n, s) for n in (10, 20) for s in (20.0, 30.0)] + [(15, 30.0)]
    results = pd.concat(
        [_rows(np.full(3, 0.3), 0.25, 0.28, 0.26, n_poses=n, spread_deg=s) for n, s in grid]
        + [_rows(np.full(3, 0.3), 0.25, 0.28, 0.26, distance_mm=d) for d in (1000.0, 2200.0)]
        + [_rows(np.full(3, 0.3), 0.25, 0.28, 0.26, outlier_rate=0.1)]
    )
    fig = plot_design_study(design_panels(design_summary(results)), target=0.2)
    a, _, c, _ = fig.axes
    dotted = [ln for ln in a.lines if ln.get_linestyle() == ":" and not ln.get_label().startswith("target")]
    assert len(dotted) == 2  # one per spread
    dotted = [ln for ln in c.lines if ln.get_label() == "ML with the shared systematic error"]
    np.testing.assert_allclose(dotted[0].get_ydata(), 0.28)
