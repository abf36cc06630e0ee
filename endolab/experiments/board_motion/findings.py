"""Paper 001's conclusions judged on this run's tables: the paper's numbers and claims beside ours
(:func:`comparison_table`), claim by claim with a registry of claim ids (:data:`CLAIMS`,
:func:`findings_table`), the reading of the t-tests in generated sentences (:func:`reading_table`), and
the fidelity items of the notebook's closing table (:func:`fidelity_items`). Every number and every
verdict is computed from the tables passed in.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd

from ...errors import InputError
from ..fidelity import FidelityItem, Mechanism
from .params import (
    METHODS,
    PUBLISHED,
    SIMULATED_MOUNT_DEG,
    UNIT_INDEPENDENT_SOLVERS,
    Params,
)


def comparison_table(
    summary: pd.DataFrame, ttests: pd.DataFrame, camera_rms_px: float, times: pd.DataFrame | None = None
) -> pd.DataFrame:
    """Ours beside the paper's conclusions, one row per claim and solver set."""
    rows = [
        {
            "claim": "camera calibration RMS (px)",
            "paper": PUBLISHED["camera_calibration_rms_px"],
            "solver": "",
            "ours": round(camera_rms_px, 3),
        }
    ]
    solvers = summary.solver.unique() if "solver" in summary else [None]
    for solver in solvers:
        sm = summary if solver is None else summary[summary.solver == solver]
        tt = ttests if solver is None else ttests[ttests.solver == solver]
        gain = {}
        for name, d in sm.groupby("layout", sort=False):
            m = d.set_index("method")["eq11_mean_px"]
            s = d.set_index("method")["eq11_std_px"]
            p = tt[tt.layout == name].set_index("H1")["p_one_sided"]
            p_xb, p_yb = p.get("AX=BYC < AX=XB", float("nan")), p.get("AX=BYC < AX=YB", float("nan"))
            sig = bool(p_xb < 0.05 and p_yb < 0.05)
            rows.append(
                {
                    "claim": f"{name}: AX=BYC more accurate (p < 0.05)",
                    "paper": "yes",
                    "solver": solver,
                    "ours": f"{'yes' if sig else 'no'} (means {m['AX=XB']:.2f} / {m['AX=YB']:.2f} / "
                    f"{m['AX=BYC']:.2f} px; p {p_xb:.2g}, {p_yb:.2g})",
                }
            )
            rows.append(
                {
                    "claim": f"{name}: AX=BYC has the smallest spread (no peaks)",
                    "paper": "yes",
                    "solver": solver,
                    "ours": _smallest_spread(s),
                }
            )
            gain[name] = min(m["AX=XB"], m["AX=YB"]) - m["AX=BYC"]
        rows.append(
            {
                "claim": "layout with the largest gain of AX=BYC",
                "paper": PUBLISHED["largest_gain_layout"],
                "solver": solver,
                "ours": max(gain, key=gain.get),
            }
        )
    if times is not None and len(times):
        mean = times.groupby("motion")["time_s"].mean()
        mb, me = mean.get("board", np.nan), mean.get("endoscope", np.nan)
        live = "source" in times and (times["source"] == "live").all()
        ours = (
            f"{mb:.0f} vs {me:.0f} ({'measured, this live session' if live else 'motion script, not people'})"
        )
    else:
        ours = "not simulated (came from volunteers)"
    rows.append(
        {
            "claim": "acquisition time of 30 poses, MB vs ME (s)",
            "paper": f"{PUBLISHED['acquisition_time_board_s']:.0f} vs "
            f"{PUBLISHED['acquisition_time_endoscope_s']:.0f}",
            "solver": "",
            "ours": ours,
        }
    )
    return pd.DataFrame(rows)


def _smallest_spread(std: pd.Series) -> str:
    """Whether AX = BYC has the smallest standard deviation of Eq. 11 (by method); unknown from one trial."""
    if std.isna().all():
        return "not known (one trial per method)"
    return "yes" if std.idxmin() == "AX=BYC" else f"no, {std.idxmin()}"


# --------------------------------------------------------------------------------------------------
# the paper's conclusions, claim by claim (a registry with claim ids)


def _means(summary: pd.DataFrame, solver: str) -> pd.DataFrame:
    return summary[summary.solver == solver].pivot(index="layout", columns="method", values="eq11_mean_px")


@dataclass(frozen=True, eq=False)
class Evidence:
    """The tables the paper's claims are judged on (the arguments of :func:`findings_table`)."""

    summary: pd.DataFrame
    ttests: pd.DataFrame
    camera_rms_px: float | None = None
    times: pd.DataFrame | None = None
    distance: pd.DataFrame | None = None
    poses: pd.DataFrame | None = None
    corners: pd.DataFrame | None = None
    movement: pd.DataFrame | None = None
    label: str = ""

    @property
    def layouts(self) -> list[str]:
        """The layouts of ``summary``, in its order."""
        return list(dict.fromkeys(self.summary.layout))

    @property
    def solvers(self) -> list[str]:
        """The solver sets of ``summary``, in its order."""
        return list(dict.fromkeys(self.summary.solver))

    def given(self, name: str) -> bool:
        """Whether the table (or number) ``name`` was given (a table: with rows)."""
        value = getattr(self, name)
        return value is not None and (not isinstance(value, pd.DataFrame) or len(value) > 0)


@dataclass(frozen=True)
class Claim:
    """One conclusion of the paper and how :func:`findings_table` judges it.

    Attributes
    ----------
    paper : str
        The claim, in words (the table's ``paper`` column).
    judge : callable
        ``judge(evidence, solver) -> (verdict, ours)``: holds / partly / does not hold / not testable
        / not comparable, and our numbers in words.
    solvers : str
        ``"each"``: one row per solver set of the summary (the paper's findings, judged solver set
        by solver set); ``"each unit-independent"``: the same for the sets of
        :data:`~.params.UNIT_INDEPENDENT_SOLVERS` only; any other value: one row, with this in the
        ``solver`` column.
    needs : str
        The :class:`Evidence` table it is judged on beyond the summary and the t-tests ("": none); the
        claim is left out when that table is not given.
    """

    paper: str
    judge: Callable
    solvers: str = "each"
    needs: str = ""


def _judge_accuracy(ev: Evidence, solver: str) -> tuple[str, str]:
    layouts, m = ev.layouts, _means(ev.summary, solver)
    tt = ev.ttests[ev.ttests.solver == solver]
    sig = []
    for name in layouts:
        p = tt[tt.layout == name].set_index("H1")["p_one_sided"]
        sig.append(bool(p.get("AX=BYC < AX=XB", 1.0) < 0.05 and p.get("AX=BYC < AX=YB", 1.0) < 0.05))
    k = sum(sig)
    means = "; ".join(
        f"{name}: " + " / ".join(f"{m.loc[name, method]:.2f}" for method in METHODS) + " px"
        for name in layouts
    )
    where = ", ".join(n for n, s in zip(layouts, sig, strict=True) if s) or "none"
    verdict = "holds" if k == len(layouts) else ("partly" if k else "does not hold")
    ps = "; ".join(
        f"{name}: " + " / ".join(f"{_p(tt, name, other):.2g}" for other in ("AX=XB", "AX=YB"))
        for name in layouts
    )
    return verdict, (
        f"{ev.label}: significant in {k} of {len(layouts)} layouts ({where}); one-sided p against "
        f"AX=XB / AX=YB: {ps}; mean Eq. 11 AX=XB / AX=YB / AX=BYC: {means}"
    )


def _p(ttests: pd.DataFrame, layout: str, other: str, solver: str | None = None) -> float:
    """The one-sided p of ``AX=BYC < other`` in ``layout`` (NaN when not tested)."""
    t = ttests if solver is None else ttests[ttests.solver == solver]
    p = t[(t.layout == layout) & (t.H1 == f"AX=BYC < {other}")]["p_one_sided"]
    return float(p.iloc[0]) if len(p) else float("nan")


def _judge_consistency(ev: Evidence, solver: str) -> tuple[str, str]:
    sm = ev.summary[ev.summary.solver == solver]
    if sm["eq11_std_px"].isna().all():
        return "not testable", f"{ev.label}: one trial per method, no spread to compare"
    smallest = [
        d.set_index("method")["eq11_std_px"].idxmin() == "AX=BYC" for _, d in sm.groupby("layout", sort=False)
    ]
    mx = sm.groupby("method")["eq11_max_px"].max()
    verdict = "holds" if all(smallest) else ("partly" if any(smallest) else "does not hold")
    return verdict, (
        f"AX=BYC has the smallest spread in {sum(smallest)} of {len(smallest)} layouts; "
        "largest single-trial error " + ", ".join(f"{k} {mx.get(k, np.nan):.2f}" for k in METHODS) + " px"
    )


def _judge_largest_gain(ev: Evidence, solver: str) -> tuple[str, str]:
    m = _means(ev.summary, solver)
    gain = {n: min(m.loc[n, "AX=XB"], m.loc[n, "AX=YB"]) - m.loc[n, "AX=BYC"] for n in ev.layouts}
    best = max(gain, key=gain.get)
    # a largest gain needs a gain: where AX=BYC is worse everywhere, the claim does not hold
    verdict = "holds" if best == PUBLISHED["largest_gain_layout"] and gain[best] > 0 else "does not hold"
    return verdict, "gain (best endoscope method minus AX=BYC): " + ", ".join(
        f"{n} {g:+.2f} px" for n, g in gain.items()
    )


def _judge_mechanism(ev: Evidence, solver: str) -> tuple[str, str]:
    env = ev.movement.pivot(index="layout", columns="motion", values="tracker_error_envelope_rms_mm")
    layouts, m = ev.layouts, _means(ev.summary, solver)
    agree, parts = 0, []
    for name in layouts:
        gain = min(m.loc[name, "AX=XB"], m.loc[name, "AX=YB"]) - m.loc[name, "AX=BYC"]
        me, mb = env.loc[name, "endoscope"], env.loc[name, "board"]
        agree += int(np.sign(gain) == np.sign(me - mb))
        parts.append(f"{name}: envelope ME {me:.3f} / MB {mb:.3f} mm, gain of AX=BYC {gain:+.2f} px")
    verdict = "holds" if agree == len(layouts) else ("partly" if agree else "does not hold")
    return verdict, (
        f"the method whose moving marker sees the smaller error envelope wins in {agree} "
        f"of {len(layouts)} layouts (" + "; ".join(parts) + ")"
    )


def _judge_distance(ev: Evidence, solver: str) -> tuple[str, str]:
    d = ev.distance.sort_values("board_depth_mm")
    lo, hi = d.board_depth_mm.min(), d.board_depth_mm.max()
    grow = {
        meth: (
            g.X_trans_rmse_mm.iloc[0],
            g.X_trans_rmse_mm.iloc[-1],
            g.eq11_mean_px.iloc[0],
            g.eq11_mean_px.iloc[-1],
        )
        for meth, g in d.groupby("method", sort=False)
    }
    up = all(v[3] > v[2] for v in grow.values())
    return "holds" if up else "partly", (
        f"from a board depth of {lo:.0f} to {hi:.0f} mm, Eq. 11 "
        + ", ".join(
            f"{k} {v[2]:.2f} -> {v[3]:.2f} px (X {v[0]:.2f} -> {v[1]:.2f} mm RMS)" for k, v in grow.items()
        )
    )


def _judge_pose_cost(ev: Evidence, solver: str) -> tuple[str, str]:
    poses = ev.poses
    n0 = 30 if 30 in set(poses.n_poses) else int(poses.n_poses.max())
    q = poses[(poses.n_poses == n0)].set_index(["solver", "method"])
    b = q.xs(q.index.get_level_values(0)[0], level="solver")["crlb_X_trans_rmse_mm"]
    ach = q["X_trans_rmse_mm"]
    best = {meth: ach.xs(meth, level="method").min() for meth in METHODS}
    verdict = "holds" if best["AX=BYC"] < min(best["AX=XB"], best["AX=YB"]) else "does not hold"
    return verdict, (
        f"at {n0} poses ({poses.layout.iloc[0]}), X translation RMS, best solver: "
        f"AX=XB {best['AX=XB']:.3f}, AX=YB {best['AX=YB']:.3f}, AX=BYC {best['AX=BYC']:.3f} mm; "
        f"Cramer-Rao bound AX=XB/YB {b['AX=XB']:.3f}, AX=BYC {b['AX=BYC']:.3f} mm"
    )


def _judge_acquisition_time(ev: Evidence, solver: str) -> tuple[str, str]:
    mean = ev.times.groupby("motion")["time_s"].mean()
    ab = ev.times.groupby("motion")["n_abandoned"].mean()
    faster = mean["board"] < mean["endoscope"]
    return "not testable (people)", (
        f"our motion script takes {mean['board']:.0f} s moving the board and "
        f"{mean['endoscope']:.0f} s "
        f"moving the endoscope ({'board faster' if faster else 'endoscope faster'}), with "
        f"{ab['board']:.1f} and {ab['endoscope']:.1f} poses per trial abandoned for line of sight; "
        "the "
        "script's hand speeds are assumptions, equal for both bodies"
    )


def _judge_camera_rms(ev: Evidence, solver: str) -> tuple[str, str]:
    return "not comparable", (
        f"{ev.camera_rms_px:.3f} px: a consequence of the assumed image model (blur, noise, "
        "JPEG, or "
        "the projected-corner noise), not of the method"
    )


def _judge_corners(ev: Evidence, solver: str) -> tuple[str, str]:
    # the unit-independent sets only: the Kronecker systems' mixed units (Eq. 7, Li) swamp the corners
    c = ev.corners[ev.corners.solver.isin(["endolab", "ml"])].groupby("method")
    c = c["eq11_rendered_minus_projected_px"].mean()
    return "", (
        "mean Eq. 11 change rendered - projected over the common trials, endolab's solvers "
        "and ML: " + ", ".join(f"{k} {v:+.3f} px" for k, v in c.items())
    )


CLAIMS = {
    "P001-1": Claim(
        "moving the board (AX=BYC) is significantly more accurate than moving the endoscope, "
        "in all layouts (one-sided p < 0.05)",
        _judge_accuracy,
    ),
    "P001-2": Claim(
        "AX=BYC is consistent, without the peak errors of the endoscope methods", _judge_consistency
    ),
    "P001-3": Claim("the gain of AX=BYC is largest in layout 1 (both near the tracker)", _judge_largest_gain),
    "P001-4": Claim(
        "moving the board wins because its marker moves less, through less tracker error (Fig. 4)",
        _judge_mechanism,
        solvers="each unit-independent",
        needs="movement",
    ),
    "P001-5": Claim(
        "the board and the endoscope should be as close to the tracker as possible",
        _judge_distance,
        solvers="endolab",
        needs="distance",
    ),
    "P001-6": Claim(
        "the extra marker and the extra unknown Y of AX=BYC cost less than its gain",
        _judge_pose_cost,
        solvers="all",
        needs="poses",
    ),
    "P001-7": Claim(
        f"moving the board is faster: {PUBLISHED['acquisition_time_board_s']:.0f} s against "
        f"{PUBLISHED['acquisition_time_endoscope_s']:.0f} s for 30 poses (four volunteers)",
        _judge_acquisition_time,
        solvers="",
        needs="times",
    ),
    "P001-8": Claim(
        f"camera calibration RMS {PUBLISHED['camera_calibration_rms_px']} px",
        _judge_camera_rms,
        solvers="",
        needs="camera_rms_px",
    ),
    "P001-9": Claim(
        "(not in the paper) corners detected in rendered images instead of projected with noise",
        _judge_corners,
        solvers="",
        needs="corners",
    ),
}
"""The paper's conclusions (and one of ours), by claim id, in the order of :func:`findings_table`'s rows:
P001-1 to P001-3 are the results of section 3 (judged for each solver set), P001-4 the mechanism of
Fig. 4, P001-5 and P001-6 section 4's advice and its cost, P001-7 Fig. 6b, P001-8 the camera
calibration, P001-9 the corner model (not in the paper)."""


def _claim_rows(claim: Claim, ev: Evidence, solvers) -> list[dict]:
    rows = []
    for solver in solvers:
        verdict, ours = claim.judge(ev, solver)
        rows.append({"paper": claim.paper, "solver": solver, "verdict": verdict, "ours": ours})
    return rows


def findings_table(
    summary: pd.DataFrame,
    ttests: pd.DataFrame,
    *,
    camera_rms_px: float | None = None,
    times: pd.DataFrame | None = None,
    distance: pd.DataFrame | None = None,
    poses: pd.DataFrame | None = None,
    corners: pd.DataFrame | None = None,
    movement: pd.DataFrame | None = None,
    label: str = "",
) -> pd.DataFrame:
    """The paper's conclusions beside ours, in words, every number taken from the tables given.

    One row per claim of :data:`CLAIMS` (and solver set, for the claims judged per solver set) whose
    table is given: first the results of section 3 for each solver set in turn, then the others in
    the registry's order.

    Parameters
    ----------
    summary, ttests : pandas.DataFrame
        From :func:`summary_table` and :func:`ttest_table` (the trials the claims are judged on).
    camera_rms_px : float, optional
    times : pandas.DataFrame, optional
        :func:`acquisition_time_table`.
    distance, poses : pandas.DataFrame, optional
        :func:`~endolab.experiments.board_motion.distance_table`,
        :func:`~endolab.experiments.board_motion.poses_table` (or their studies' converters).
    corners : pandas.DataFrame, optional
        :func:`corner_comparison_table`.
    movement : pandas.DataFrame, optional
        :func:`movement_table`: checks whether the better method is the one whose moving marker stays
        where the tracker's error envelope is smaller (the paper's mechanism, Fig. 4).
    label : str
        Says which trials ``summary`` holds (e.g. "30 simulated trials").

    Returns
    -------
    pandas.DataFrame
        Columns ``paper`` (the claim), ``solver``, ``verdict`` (holds / partly / does not hold / not
        testable) and ``ours`` (the numbers, in words).
    """
    ev = Evidence(summary, ttests, camera_rms_px, times, distance, poses, corners, movement, label)
    each = [c for c in CLAIMS.values() if c.solvers == "each"]
    rows = [r for solver in ev.solvers for c in each for r in _claim_rows(c, ev, [solver])]
    for c in CLAIMS.values():
        if c.solvers == "each" or (c.needs and not ev.given(c.needs)):
            continue
        unit_free = [sv for sv in ev.solvers if sv in UNIT_INDEPENDENT_SOLVERS]
        solvers = unit_free if c.solvers == "each unit-independent" else [c.solvers]
        rows += _claim_rows(c, ev, solvers)
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------------------------------
# the reading of the t-tests and the fidelity items


def _significant(ttests: pd.DataFrame, solver: str, layout: str, other: str, alpha: float) -> bool:
    return bool(_p(ttests, layout, other, solver) < alpha)


def _gains(summary: pd.DataFrame, solver: str) -> dict:
    """Per layout: the best moving-the-endoscope mean Eq. 11 minus AX=BYC's (px; > 0: AX=BYC better)."""
    m = _means(summary, solver)
    return {n: float(min(m.loc[n, "AX=XB"], m.loc[n, "AX=YB"]) - m.loc[n, "AX=BYC"]) for n in m.index}


def _lowest_everywhere(summary: pd.DataFrame, solver: str, column: str) -> bool:
    sm = summary[summary.solver == solver]
    return all(
        d.set_index("method")[column].idxmin() == "AX=BYC" for _, d in sm.groupby("layout", sort=False)
    )


def _largest_gain_in(summary: pd.DataFrame, solver: str, layout: str) -> bool:
    g = _gains(summary, solver)
    return bool(g.get(layout, -np.inf) > 0 and max(g, key=g.get) == layout)


_XB_CAUSE = "Tsai-Lenz at the simulator's X = Rx(180 deg), its singular point (set 'rxpi-li')"
_YB_CAUSE = "Li's Kronecker system set up as OpenCV does, the camera pose on the left (set 'rxpi-li')"
_BOTH_CAUSE = "both set-up artefacts of the earlier set: Tsai at Rx(180 deg), Li camera-left ('rxpi-li')"


def _ttest_items(summary, ttests, alpha: float, mechanism: str | None) -> list:
    """Sect. 3's t-tests, one item per layout and moving-the-endoscope method (the paper's solvers)."""
    items = []
    m = _means(summary, "paper")
    for name in m.index:
        for other, cause in (("AX=XB", _XB_CAUSE), ("AX=YB", _YB_CAUSE)):
            mech = None
            if mechanism is not None:
                mech = Mechanism(cause, _significant(ttests, mechanism, name, other, alpha))
            note = (
                f"the paper's solvers: Eq. 11 means {m.loc[name, 'AX=BYC']:.2f} against "
                f"{m.loc[name, other]:.2f} px, one-sided Welch p = {_p(ttests, name, other, 'paper'):.2g}"
            )
            if "endolab" in set(ttests.solver):
                note += (
                    f"; endolab's unit-independent closed forms p = {_p(ttests, name, other, 'endolab'):.2g}"
                )
            items.append(
                FidelityItem(
                    f"{name}: AX=BYC more accurate than {other} (one-sided p < {alpha:g}, Sect. 3)",
                    True,
                    _significant(ttests, "paper", name, other, alpha),
                    mechanism=mech,
                    note=note,
                )
            )
    return items


def _claim_items(summary, ttests, *, distance, poses, movement, mechanism: str | None) -> list:
    """The paper's other claims judged on this run (the paper's solvers unless said)."""
    mech = (lambda cause, v: Mechanism(cause, v)) if mechanism is not None else (lambda cause, v: None)
    gains = _gains(summary, "paper")
    items = [
        FidelityItem(
            "Fig. 6(a): AX=BYC has the lowest mean Eq. 11 in every layout (read from the plot)",
            True,
            _lowest_everywhere(summary, "paper", "eq11_mean_px"),
            mechanism=mech(_BOTH_CAUSE, mechanism and _lowest_everywhere(summary, mechanism, "eq11_mean_px")),
            note="the paper gives Fig. 6(a)'s errors only as a plot; mean Eq. 11 gain of AX=BYC over "
            "the best endoscope method, the paper's solvers: "
            + ", ".join(f"{n} {g:+.2f} px" for n, g in gains.items()),
        ),
        FidelityItem(
            "AX=BYC is consistent, without peaks: the smallest spread of Eq. 11 in every layout (Sect. 3)",
            True,
            _lowest_everywhere(summary, "paper", "eq11_std_px"),
            mechanism=mech(_BOTH_CAUSE, mechanism and _lowest_everywhere(summary, mechanism, "eq11_std_px")),
            note="the standard deviation over the trials, per layout and method (p001_fig6a_summary)",
        ),
        FidelityItem(
            "the gain of AX=BYC is largest in layout 1, both near the tracker (Discussion)",
            True,
            _largest_gain_in(summary, "paper", "layout 1"),
            mechanism=mech(_BOTH_CAUSE, mechanism and _largest_gain_in(summary, mechanism, "layout 1")),
            note="a positive gain, largest in layout 1; endolab's unit-independent closed forms: "
            + (
                ", ".join(f"{n} {g:+.2f} px" for n, g in _gains(summary, "endolab").items())
                if "endolab" in set(summary.solver)
                else "not run"
            ),
        ),
    ]
    ev = Evidence(summary, ttests, distance=distance, poses=poses, movement=movement)
    for claim_id, solver, given in (("P001-4", "endolab", movement), ("P001-5", "endolab", distance)):
        if given is not None and len(given) and solver in set(summary.solver):
            verdict, ours = CLAIMS[claim_id].judge(ev, solver)
            items.append(
                FidelityItem(
                    f"{CLAIMS[claim_id].paper} (endolab's unit-independent closed forms)",
                    True,
                    verdict == "holds",
                    note=f"{verdict}: {ours}",
                )
            )
    if poses is not None and len(poses):
        verdict, ours = CLAIMS["P001-6"].judge(ev, "all")
        items.append(FidelityItem(CLAIMS["P001-6"].paper, True, verdict == "holds", note=ours))
    return items


def fidelity_items(
    summary: pd.DataFrame,
    ttests: pd.DataFrame,
    *,
    camera_rms_px: float,
    camera_rms_projected_px: float | None = None,
    times: pd.DataFrame | None = None,
    distance: pd.DataFrame | None = None,
    poses: pd.DataFrame | None = None,
    movement: pd.DataFrame | None = None,
    n_trials: int = 30,
    params: Params | None = None,
    alpha: float = 0.05,
) -> list:
    """Paper 001's fidelity items (:class:`~endolab.experiments.fidelity.FidelityItem`) from this run.

    The audit's rows for paper 001: the camera calibration RMS (with the projected-corner calibration
    as the mechanism: the corner noise), the protocol's sizes (set from the paper), Fig. 6(a)'s
    ordering, Sect. 3's t-tests per layout and method, the consistency and the layout of the largest
    gain, judged on the paper's solvers as the paper writes them; each with the earlier solver set
    ``"rxpi-li"`` (Tsai at the simulator's Rx(180 deg), Li camera-left) as its mechanism when
    ``summary`` holds it. Then the Discussion's claims that this run tests (``movement``,
    ``distance``, ``poses`` given) and the acquisition times, which simulation cannot reproduce.

    Parameters
    ----------
    summary, ttests : pandas.DataFrame
        :func:`summary_table` and :func:`ttest_table` of the Monte-Carlo trials (with the ``"paper"``
        solver set).
    camera_rms_px : float
        Zhang's RMS from the rendered and detected calibration views (px).
    camera_rms_projected_px : float, optional
        Zhang's RMS with projected corners plus the assumed noise (the mechanism of the first item).
    times, distance, poses, movement : pandas.DataFrame, optional
        :func:`acquisition_time_table`, the distance and pose-count tables, :func:`movement_table`.
    n_trials : int
        Trials per layout of ``summary`` (the paper's 30 in full mode).
    params : Params, optional
    alpha : float

    Returns
    -------
    list of FidelityItem
    """
    params = Params() if params is None else params
    if "paper" not in set(summary.solver):
        raise InputError("fidelity_items judges the paper's solvers: summary has no 'paper' rows")
    mechanism = "rxpi-li" if "rxpi-li" in set(summary.solver) else None
    mech = (
        None
        if camera_rms_projected_px is None
        else Mechanism(
            f"projected corners with {params.corner_noise_px:g} px Gaussian noise per axis "
            "(an assumption, not fitted)",
            float(camera_rms_projected_px),
        )
    )
    items = [
        FidelityItem(
            "camera calibration RMS, Zhang on 30 views (Sect. 3)",
            PUBLISHED["camera_calibration_rms_px"],
            float(camera_rms_px),
            "px",
            mechanism=mech,
            note="the recorded views, rendered and detected: the simulated images are sharper than the "
            "paper's endoscope video",
        ),
        FidelityItem(
            "poses per calibration trial (Sect. 2.4)",
            float(PUBLISHED["n_poses"]),
            float(params.n_poses),
            from_paper=True,
            note="Params.n_poses",
        ),
        FidelityItem(
            "held-out evaluation poses (Sect. 2.4)",
            float(PUBLISHED["n_eval_poses"]),
            float(params.n_eval_poses),
            from_paper=True,
            note="Params.n_eval_poses, shared by the trials of a layout and motion",
        ),
        FidelityItem(
            "trials per layout and method (Sect. 2.4)",
            float(PUBLISHED["n_trials"]),
            float(n_trials),
            from_paper=True,
            note="the Monte-Carlo study's trials in this run (FAST mode runs fewer)",
        ),
    ]
    items += _ttest_items(summary, ttests, alpha, mechanism)
    items += _claim_items(
        summary, ttests, distance=distance, poses=poses, movement=movement, mechanism=mechanism
    )
    script = ""
    if times is not None and len(times):
        mean = times.groupby("motion")["time_s"].mean()
        script = f"; the motion script gives {mean.get('board', np.nan):.0f} s (MB) and "
        script += f"{mean.get('endoscope', np.nan):.0f} s (ME) from assumed hand speeds"
    for motion, key in (
        ("board (MB)", "acquisition_time_board_s"),
        ("endoscope (ME)", "acquisition_time_endoscope_s"),
    ):
        items.append(
            FidelityItem(
                f"time to acquire 30 poses moving the {motion}, four volunteers (Sect. 3, Fig. 6b)",
                PUBLISHED[key],
                float("nan"),
                "s",
                simulable=False,
                note="people's times, which no simulator models" + script,
            )
        )
    return items


_READING_LABEL = {
    "paper": "the paper's solvers as it writes them (Tsai-Lenz at the run's mounting, Eq. 2-7 with the "
    "tracker pose on the left, Eq. 7-9)",
    "rxpi-li": "the earlier set (Tsai-Lenz at the simulator's X = Rx(180 deg), Li's system with the camera "
    "pose on the left, Eq. 7-9)",
    "endolab": "endolab's unit-independent closed forms (kronecker, rotation-first)",
    "ml": "maximum likelihood on the raw poses and corners",
}


def _count_phrase(k: int, n: int) -> str:
    return "none" if k == 0 else ("all" if k == n else f"{k}")


def reading_table(
    summary: pd.DataFrame,
    ttests: pd.DataFrame,
    *,
    alpha: float = 0.05,
    mounting: pd.DataFrame | None = None,
    mount_deg: float | None = None,
) -> pd.DataFrame:
    """What this run's t-tests say, in sentences whose every number and direction comes from the tables.

    One row per solver set of ``summary`` (``topic``, ``reading``): in how many layouts AX = BYC is
    significantly more accurate than AX = XB and than AX = YB (one-sided Welch at ``alpha``), with the
    p values and the mean Eq. 11; then, given the mounting sweep (:func:`~.study.board_mounting_table`),
    Tsai-Lenz's X rotation error at the simulator's mounting and at ``mount_deg`` beside the Kronecker
    form's.
    """
    rows = []
    for solver in dict.fromkeys(summary.solver):
        m = _means(summary, solver)
        layouts = list(m.index)
        n = len(layouts)
        sig = {o: [_significant(ttests, solver, L, o, alpha) for L in layouts] for o in ("AX=XB", "AX=YB")}
        kx, ky = sum(sig["AX=XB"]), sum(sig["AX=YB"])
        ps = "; ".join(
            f"{L} p = {_p(ttests, L, 'AX=XB', solver):.2g} / {_p(ttests, L, 'AX=YB', solver):.2g}"
            for L in layouts
        )
        means = "; ".join(f"{L} " + " / ".join(f"{m.loc[L, k]:.2f}" for k in METHODS) for L in layouts)
        both = sum(a and b for a, b in zip(sig["AX=XB"], sig["AX=YB"], strict=True))
        verdict = (
            "the paper's conclusion holds with this set"
            if both == n
            else ("it holds in part" if both else "moving the board is not the better method with this set")
        )
        rows.append(
            {
                "topic": _READING_LABEL.get(solver, solver),
                "reading": f"AX=BYC is significantly more accurate (one-sided p < {alpha:g}) than AX=XB in "
                f"{_count_phrase(kx, n)} and than AX=YB in {_count_phrase(ky, n)} of the {n} layouts "
                f"({ps}, against AX=XB / AX=YB); mean Eq. 11 AX=XB / AX=YB / AX=BYC: {means} px; {verdict}",
            }
        )
    if mounting is not None and len(mounting):
        rows.append({"topic": "Tsai-Lenz's singular point", "reading": _tsai_reading(mounting, mount_deg)})
    return pd.DataFrame(rows)


def _tsai_reading(mounting: pd.DataFrame, mount_deg: float | None) -> str:
    """Tsai's mean X rotation error at 180 deg and at ``mount_deg`` against Kronecker's, per layout."""
    mount = Params().scope_mount_deg if mount_deg is None else float(mount_deg)

    def err(form: str, at: float) -> str:
        d = mounting[(mounting.closed_form == form) & (mounting.method == "AX=XB")]
        d = d[np.isclose(d.scope_mount_deg, at)]
        return " / ".join(f"{v:.3g}" for v in d.X_rot_err_mean_deg) if len(d) else "not swept"

    n = int(mounting.n_trials.max())
    return (
        f"mean X rotation error per layout ({' / '.join(dict.fromkeys(mounting.layout))}), the same "
        f"trials relabelled: Tsai-Lenz {err('tsai', SIMULATED_MOUNT_DEG)} deg at the simulator's "
        f"{SIMULATED_MOUNT_DEG:g} deg, {err('tsai', mount)} deg at {mount:g} deg; OpenCV's Tsai "
        f"{err('opencv-tsai', SIMULATED_MOUNT_DEG)} and {err('opencv-tsai', mount)} deg; Kronecker "
        f"{err('kronecker', SIMULATED_MOUNT_DEG)} and {err('kronecker', mount)} deg"
        + f" ({n} trials per layout)"
    )
