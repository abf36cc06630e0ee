"""Paper 000's findings judged from this run: the fidelity table (:func:`fidelity_items`) and the
notebook's closing note computed from it (:func:`closing_note`).

Each row sets a published number or claim of paper 000 beside this run's, with the variant that tests
the explanation of a difference (:mod:`endolab.experiments.fidelity` computes the verdict).
"""

from __future__ import annotations

import math

import numpy as np

from ..fidelity import FidelityItem, Mechanism, agree
from .params import PUBLISHED, Params


def _span(values) -> tuple[float, float]:
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    return (float(v.min()), float(v.max())) if v.size else (math.nan, math.nan)


def _rises_past_80(exp3, col: str = "paper_px") -> bool:
    """Fig. 7's shape (Discussion: "the error approximately doubled when the rotation angle exceeded
    80 deg"): the mean RMS beyond 80 deg from the Initial Pose is at least 1.5 times the mean within."""
    far = exp3.loc[exp3["theta_true_deg"].abs() > 80.0, col].mean()
    near = exp3.loc[exp3["theta_true_deg"].abs() <= 80.0, col].mean()
    return bool(far >= 1.5 * near)


def _fig7_items(readings: dict, redraw: dict | None, em_parameters=None) -> list:
    """Fig. 7's items: the paper's reading, the EM-chain scenario and (given) the earlier protocol."""
    paper, chain = readings["paper"], readings["em_chain"]
    pub_range, pub_mean = PUBLISHED["rms_range_px"], PUBLISHED["rms_mean_px"]
    by_paper = "Exp. 3 read as the paper writes it (plate pose from a reference image, EM through theta only)"
    items = [
        FidelityItem(
            "Fig. 7 RMS range (Abstract, Exp. 3)",
            pub_range,
            _span(paper["paper_px"]),
            "px",
            note="the paper's reading; the reference image (at the Initial Pose) left out",
        ),
        FidelityItem(
            "Fig. 7 RMS mean (Abstract)",
            pub_mean,
            float(paper["paper_px"].mean()),
            "px",
            mechanism=_sweep_mechanism(
                em_parameters,
                "em_pos_accuracy_mm",
                "paper_reading_mean_px",
                pub_mean,
                "the EM field's systematic position error along EMS2's circle (theta's EM error)",
            ),
            note=f"the paper's reading, {paper['paper_px'].notna().sum()} images from "
            f"{paper['theta_true_deg'].min():.0f} to {paper['theta_true_deg'].max():.0f} deg",
        ),
        FidelityItem(
            "Fig. 7 shape: the error about doubles beyond 80 deg (Discussion)",
            True,
            _rises_past_80(paper),
            note="holds if the mean beyond 80 deg is >= 1.5 x the mean within",
        ),
        FidelityItem(
            "Fig. 7: the image centre as O_IMG is worse than O_IMG (Exp. 3)",
            True,
            bool(paper["image_centre_px"].mean() > paper["paper_px"].mean()),
            note="mean RMS of the image-centre baseline against the paper's method, paper's reading",
        ),
    ]
    for label, value, kind in (
        ("range", _span(chain["paper_px"]), pub_range),
        ("mean", float(chain["paper_px"].mean()), pub_mean),
    ):
        alt = _span(paper["paper_px"]) if label == "range" else float(paper["paper_px"].mean())
        items.append(
            FidelityItem(
                f"Fig. 7 RMS {label}, em_chain reading (a scenario beyond the paper)",
                kind,
                value,
                "px",
                mechanism=Mechanism(by_paper, alt),
                note="AR through EMS1, the field generator and the plate sensor; the same images",
            )
        )
    items.append(
        FidelityItem(
            "Fig. 7 shape, em_chain reading",
            True,
            _rises_past_80(chain),
            mechanism=Mechanism(by_paper, _rises_past_80(paper)),
            note="the same rule as above",
        )
    )
    if redraw is not None:
        old, new = float(redraw["em_chain"]["paper_px"].mean()), float(redraw["paper"]["paper_px"].mean())
        items.append(
            FidelityItem(
                "Fig. 7 RMS mean, the earlier protocol (em_chain, a re-drawn view)",
                pub_mean,
                old,
                "px",
                mechanism=Mechanism(by_paper + ", the same recorded images", new),
                note="data/oblique_000's own Experiment 3: the telescope re-posed at random for it",
            )
        )
    return items


def _table1_items(table1, sd_sweep) -> list:
    t1 = table1.dropna(subset=["O_EMS1_x_mm"])
    pub = PUBLISHED["table1"]
    items = []
    for i, axis in enumerate("xyz"):
        items.append(
            FidelityItem(
                f"Table 1 O_EMS1 {axis} (mm)",
                _span([r["O_EMS1_mm"][i] for r in pub]),
                _span(t1[f"O_EMS1_{axis}_mm"]),
                "mm",
                from_paper=True,
                note="the simulated rotation centre is Table 1's mean (sim.endoscopes.P_SCOPE_ROTCENTRE_MM)",
            )
        )
    spread = {a: float(np.ptp(t1[f"O_EMS1_{a}_mm"])) for a in "xyz"}
    pub_spread = {a: float(np.ptp([r["O_EMS1_mm"][i] for r in pub])) for i, a in enumerate("xyz")}
    items.append(
        FidelityItem(
            "Table 1: z of O_EMS1 varies most (Discussion)",
            max(pub_spread, key=pub_spread.get) == "z",
            max(spread, key=spread.get) == "z",
            note="the spread over the five calibrations, per axis",
        )
    )
    items.append(
        FidelityItem(
            "Table 1 distance mean (mm)",
            _span([r["distance_mm"][0] for r in pub]),
            _span(t1["distance_mean_mm"]),
            "mm",
            from_paper=True,
            note="the simulated EMS2 radius is Table 1's mean (sim.endoscopes.HEAD_SENSOR_RADIUS_MM)",
        )
    )
    mech = _sd_mechanism(sd_sweep) if sd_sweep is not None else None
    items.append(
        FidelityItem(
            "Table 1 distance sd (mm)",
            _span([r["distance_mm"][1] for r in pub]),
            _span(t1["distance_sd_mm"]),
            "mm",
            mechanism=mech,
            note="EM jitter alone at the simulator's levels; the candidate cause is swept (table1_sd_sweep)",
        )
    )
    return items


def _nearest_agreeing(candidates, pub, default):
    """From ``(value, result)`` pairs: among the results that agree with ``pub``, the value nearest
    ``default`` (the smallest change of the cause that explains the difference); else the result
    nearest ``pub``. None without a finite candidate."""
    cand = [(v, r) for v, r in candidates if all(math.isfinite(x) for x in np.atleast_1d(r))]
    if not cand:
        return None
    ok = [(v, r) for v, r in cand if agree(pub, r)]
    if ok:
        return min(ok, key=lambda vr: abs(vr[0] - default))
    mid = float(np.mean(pub))
    return min(cand, key=lambda vr: abs(math.log(max(float(np.mean(vr[1])), 1e-12) / mid)))


def _sd_mechanism(sd_sweep) -> Mechanism | None:
    """The swept value of Table 1's sd cause nearest its default whose sd range agrees with the paper's
    (:func:`_nearest_agreeing`): reported, never adopted."""
    pub = _span([r["distance_mm"][1] for r in PUBLISHED["table1"]])
    name = str(sd_sweep["parameter"].iloc[0])
    default = sd_sweep.loc[sd_sweep["default"].astype(bool), "value"]
    d = float(default.iloc[0]) if len(default) else 0.0
    spans = [(float(v), _span(g["distance_sd_mm"])) for v, g in sd_sweep.groupby("value")]
    best = _nearest_agreeing(spans, pub, d)
    if best is None:
        return None
    return Mechanism(f"{name} = {best[0]:g} (default {d:g}; swept {sorted(set(sd_sweep['value']))})", best[1])


def _sweep_mechanism(table, parameter: str, column: str, pub, cause: str) -> Mechanism | None:
    """From :func:`~.sweeps.em_parameter_sweep`: the value of ``parameter`` nearest its default whose
    ``column`` agrees with ``pub`` (:func:`_nearest_agreeing`), as a mechanism: reported, never adopted."""
    if table is None or not len(table):
        return None
    rows = table[table["parameter"] == parameter]
    default = rows.loc[rows["default"].astype(bool), "value"]
    if not len(default):
        return None
    d = float(default.iloc[0])
    rows = rows[~rows["default"].astype(bool)]
    best = _nearest_agreeing([(float(r["value"]), float(r[column])) for _, r in rows.iterrows()], pub, d)
    if best is None:
        return None
    return Mechanism(f"{cause}: {parameter} = {best[0]:g} (default {d:g})", best[1])


def _table2_items(t2, params: Params, scope) -> list:
    near = t2[t2["case"].str.startswith("Exp. 1")]["dist_ref_eq2_px"]
    items = [
        FidelityItem(
            "Table 2, theta in [175, 185] deg",
            PUBLISHED["table2_px"]["theta_175_185"],
            _span(near),
            "px",
            note="distance of each Exp. 1 O_IMG from their mean: the SIC principal point's scatter",
        )
    ]
    w, h = params.image_size
    pp = float(np.linalg.norm(scope.camera.K[:2, 2] - [(w - 1) / 2, (h - 1) / 2]))
    for case, key in (
        ("image centre", "image_centre"),
        ("theta ~ 170 deg", "theta_170"),
        ("theta ~ 160 deg", "theta_160"),
        ("theta ~ 150 deg", "theta_150"),
    ):
        v = t2.loc[t2["case"] == case, "dist_ref_eq2_px"]
        note = (
            f"the simulated principal point is {pp:.0f} px from the image centre (another laparoscope's)"
            if key == "image_centre"
            else f"set by the assumed O_IMG decentre, {params.decentre_px:g} px (decentre_px)"
        )
        items.append(
            FidelityItem(
                f"Table 2, {case}",
                float(PUBLISHED["table2_px"][key]),
                float(v.iloc[0]) if len(v) else math.nan,
                "px",
                note=note,
            )
        )
    return items


def _other_items(results) -> list:
    """Fig. 6's claim, the RANSAC time and the human times."""
    f6 = results.fig6
    c_dist = f6.loc[f6["point"].str.startswith("C("), "to_O_IMG_px"].mean()
    centre = f6.loc[f6["point"] == "image centre", "to_O_IMG_px"]
    ransac = float(results.trial.calibration.timings_s["ransac_s"])
    return [
        FidelityItem(
            "Fig. 6: O_IMG is nearer the image centre than the principal points",
            True,
            bool(len(centre) and float(centre.iloc[0]) < c_dist),
            note=f"mean distance C -> O_IMG {c_dist:.1f} px; image centre -> mean O_IMG "
            f"{float(centre.iloc[0]) if len(centre) else math.nan:.1f} px (the simulated camera's)",
        ),
        FidelityItem(
            "RANSAC O_EMS1 (2000 loops) under 0.5 s (step 1)",
            True,
            ransac < PUBLISHED["ransac_s"],
            note=f"measured here: {ransac:.3f} s (a different CPU)",
        ),
        FidelityItem(
            "calibration time, 2 min 8 s (Exp. 1)",
            PUBLISHED["calibration_s"],
            math.nan,
            "s",
            simulable=False,
            note="a person's time; the simulated timeline is a script's",
        ),
        FidelityItem(
            "fCalib time, 14 s (step 2, from [17])",
            PUBLISHED["fcalib_s"],
            math.nan,
            "s",
            simulable=False,
            note="a person's time",
        ),
    ]


def fidelity_items(
    results, *, table1_sd_sweep=None, redraw: dict | None = None, em_parameters=None, calibrations=None
) -> list:
    """Paper 000's fidelity items (:class:`~endolab.experiments.fidelity.FidelityItem`) from one run.

    Every row of the audit's paper-000 table: SIC RMS, Table 1 (``O_EMS1``, the distance mean and sd),
    the Pose 1 -> Pose 2 angle, Table 2, Fig. 7 (range, mean, shape, the image-centre baseline) by the
    paper's reading, by the EM-chain scenario and (``redraw``) by the earlier protocol, over freehand
    calibrations (``calibrations``), Fig. 6's claim, the RANSAC time and the human times (not
    simulable). Values are the run's; the verdict is :func:`~endolab.experiments.fidelity.verdict`'s.

    Parameters
    ----------
    results : Results
        :func:`~.run.run`'s (``readings`` holds both readings).
    table1_sd_sweep : pandas.DataFrame, optional
        :func:`~.sweeps.table1_sd_sweep`: its value that gives the paper's sd is the sd's mechanism.
    redraw : dict of str to pandas.DataFrame, optional
        ``{"paper": ..., "em_chain": ...}``: :func:`~.readings.experiment3` of a trial with the
        earlier re-drawn view (the recorded session's own Experiment 3).
    em_parameters : pandas.DataFrame, optional
        :func:`~.sweeps.em_parameter_sweep`: its ``em_pos_accuracy_mm`` rows give the mechanism of the
        paper reading's Fig. 7 mean (theta's EM error comes from EMS2's position about EMS1).
    calibrations : pandas.DataFrame, optional
        :func:`~.study.oblique_angle_table` (Fig. 7 over freehand calibrations).

    Returns
    -------
    list of FidelityItem
    """
    t1, params = results.table1, results.params
    sic = np.r_[t1["sic_rms_1_px"], t1["sic_rms_2_px"]]
    items = [
        FidelityItem(
            "SIC RMS of the 10 SICs (Results, Exp. 1)",
            PUBLISHED["sic_rms_px"][0],
            float(np.nanmean(sic)),
            "px",
            note=f"rendered images (blur {params.blur_sigma_px:g} px, noise {params.noise_sigma_dn:g} DN, "
            f"JPEG q{params.jpeg_quality}: assumptions, not varied here)",
        ),
        *_table1_items(t1, table1_sd_sweep),
        FidelityItem(
            "Pose 1 -> Pose 2 angle (Exp. 1)",
            PUBLISHED["pose_angle_range_deg"],
            _span(t1["theta12_deg"]),
            "deg",
            note=f"set by the simulated user (user_sd_deg {params.user_sd_deg:g} deg, an assumption) "
            "and the guidance",
        ),
        *_table2_items(results.table2, params, results.trial.scope),
        *_fig7_items(results.readings, redraw, em_parameters),
    ]
    if calibrations is not None and len(calibrations):
        per = calibrations.groupby("trial")["paper_px"].mean()
        o_img = (
            calibrations.groupby("trial")["O_IMG_only_px"].mean()
            if "O_IMG_only_px" in calibrations
            else per * np.nan
        )
        items.append(
            FidelityItem(
                "Fig. 7 RMS mean, median over freehand calibrations (paper's reading)",
                PUBLISHED["rms_mean_px"],
                float(per.median()),
                "px",
                note=f"{len(per)} calibrations, each its own Fig. 7 mean; range {per.min():.1f}-"
                f"{per.max():.1f} px; O_IMG alone (Eq. 2, the SIC principal points) {o_img.median():.1f} px "
                "(median)",
            )
        )
    return items + _other_items(results)


def _dominant_far(exp3) -> str:
    """The single source with the largest mean RMS beyond 80 deg from the Initial Pose."""
    far = exp3[exp3["theta_true_deg"].abs() > 80.0]
    cols = [
        c for c in far.columns if c.endswith("_only_px") and c != "model_only_px" and far[c].notna().any()
    ]
    return max(cols, key=lambda c: far[c].mean()).replace("_only_px", "") if cols else "n/a"


def _sd_needed(sd_sweep, pub) -> str:
    """ "<parameter> = v" of the smallest swept value whose sd range agrees with the paper's, or a phrase."""
    if sd_sweep is None or not len(sd_sweep):
        return "not swept"
    name = str(sd_sweep["parameter"].iloc[0])
    for v, g in sorted(sd_sweep.groupby("value"), key=lambda kv: kv[0]):
        if agree(pub, _span(g["distance_sd_mm"])):
            err = float(g["O_EMS1_err_mm"].max())
            return f"{name} = {v:g} (O_EMS1 then up to {err:.1f} mm from the truth)"
    top = sd_sweep.groupby("value")["distance_sd_mm"].max()
    return f"no swept {name} (largest {top.index.max():g}: sd up to {top.iloc[-1]:.2f} mm)"


def closing_note(results, items, *, scenarios=None, sd_sweeps=(), redraw: dict | None = None) -> str:
    """The notebook's closing prose: what this run's numbers say, as Markdown (every number computed).

    Parameters
    ----------
    results : Results
    items : list of FidelityItem
        :func:`fidelity_items` of the same run.
    scenarios : pandas.DataFrame, optional
        :func:`~.sweeps.em_chain_scenarios`.
    sd_sweeps : sequence of pandas.DataFrame
        :func:`~.sweeps.table1_sd_sweep` tables (one per candidate cause).
    redraw : dict, optional
        :func:`~.sweeps.redraw_readings`.

    Returns
    -------
    str
    """
    from ..fidelity import verdict

    paper, chain = results.readings["paper"], results.readings["em_chain"]
    lo, hi = _span(paper["paper_px"])
    counts = {}
    for it in items:
        counts[verdict(it)] = counts.get(verdict(it), 0) + 1
    out = [
        f"* **Fig. 7 by the paper's reading** (plate pose from a reference image, EM through theta only): "
        f"mean {paper['paper_px'].mean():.1f} px, range {lo:.1f}-{hi:.1f} px (the paper: "
        f"{PUBLISHED['rms_mean_px']} px, {PUBLISHED['rms_range_px'][0]}-{PUBLISHED['rms_range_px'][1]} px); "
        f"the error {'does' if _rises_past_80(paper) else 'does not'} rise past 80 deg by 1.5x or more, and "
        f"beyond 80 deg the largest single source is {_dominant_far(paper)}.",
        f"* **The em_chain scenario** (AR through EMS1, the field generator and the plate sensor, beyond "
        f"the paper) on the same images: mean {chain['paper_px'].mean():.1f} px; beyond 80 deg the largest "
        f"single source is {_dominant_far(chain)}.",
    ]
    if scenarios is not None and len(scenarios):
        parts = [
            f"{r.site}, roll {r.roll_deg:g} deg (EMS1 turned {r.telescope_turn_deg:.0f} deg, moved "
            f"{r.ems1_shift_mm:.0f} mm): {r.em_chain_mean_px:.1f} px against {r.paper_mean_px:.1f} px by the "
            f"paper's reading"
            for r in scenarios.itertuples()
        ]
        out.append(
            "* **Where the calibration was made and the telescope's roll** (em_chain): "
            + "; ".join(parts)
            + "."
        )
    if redraw is not None:
        out.append(
            f"* **The earlier protocol** (the telescope re-posed at random for Experiment 3, the recorded "
            f"session's own images): {redraw['em_chain']['paper_px'].mean():.1f} px by the em_chain reading, "
            f"{redraw['paper']['paper_px'].mean():.1f} px by the paper's reading of the same images."
        )
    t1 = results.table1
    sd_lo, sd_hi = _span(t1["distance_sd_mm"])
    pub_sd = _span([r["distance_mm"][1] for r in PUBLISHED["table1"]])
    needs = "; ".join(_sd_needed(s, pub_sd) for s in sd_sweeps) or "no cause swept"
    out.append(
        f"* **Table 1's distance sd** is {sd_lo:.2f}-{sd_hi:.2f} mm here against the paper's "
        f"{pub_sd[0]:g}-{pub_sd[1]:g} mm. The smallest swept value of each candidate cause that reaches the "
        f"paper's: {needs}. Reported, not adopted: the defaults stay."
    )
    summary = ", ".join(f"{n} {v}" for v, n in counts.items())
    out.append(f"* **Fidelity table:** {len(items)} items: {summary}.")
    return "\n".join(out)
