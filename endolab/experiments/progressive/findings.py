"""Paper 002's findings judged from this run: the fidelity table (:func:`fidelity_items`).

Each row sets a published number or claim of paper 002 beside this run's, with the variant that tests
the explanation of a difference (:mod:`endolab.experiments.fidelity` computes the verdict).
"""

from __future__ import annotations

import pandas as pd

from ..fidelity import FidelityItem, Mechanism
from .params import PUBLISHED, Params
from .tables import floor_mechanism


def _input_items(iterations: pd.DataFrame, params: Params) -> list[FidelityItem]:
    """The items whose endolab value is set from the paper: the outlier (its iteration) and the frames."""
    P, k = PUBLISHED, params.outlier_iteration
    out = iterations[iterations.iteration == k].set_index("variant")
    return [
        FidelityItem(
            f"forward error at the iteration-{k} outlier (section 4)",
            P["outlier_forward_error_mm"],
            float(out.loc["paper", "forward_error_mm"]),
            "mm",
            from_paper=True,
            note=f"by construction: a wrong marker pose injected at the paper's iteration {k}, of an assumed "
            f"{params.outlier_rot_deg:g} deg and {params.outlier_trans_mm:g} mm (not fitted)",
        ),
        FidelityItem(
            f"backward error at the iteration-{k} outlier (section 4)",
            P["outlier_backward_error_px"],
            float(out.loc["paper", "backward_error_px"]),
            "px",
            from_paper=True,
            note="by construction (the same injected pose); its size in pixels depends on the base frame",
        ),
        FidelityItem(
            "frames collected (section 4)",
            float(P["n_frames"]),
            float(params.n_frames),
            from_paper=True,
            note="set from the paper (70 frames, 60 plotted iterations); the 10 others: our base/test frames",
        ),
    ]


def _minimum(iterations: pd.DataFrame, variant: str, column: str) -> tuple[float, int]:
    g = iterations[iterations.variant == variant].set_index("iteration")[column]
    return float(g.min()), int(g.idxmin())


def fidelity_items(results, recovery: pd.DataFrame, error_summary: pd.DataFrame) -> list[FidelityItem]:
    """Paper 002's fidelity items (the audit's section-1 rows and issue 15's findings), from this run.

    Parameters
    ----------
    results : Results
        :func:`~.run.run` of the recorded (or simulated) session.
    recovery : pandas.DataFrame
        :func:`recovery_table` of the same run.
    error_summary : pandas.DataFrame
        :func:`~.study.error_source_summary` of the error-source sweep (simulated sessions).

    Returns
    -------
    list of FidelityItem
        For :func:`endolab.experiments.fidelity.fidelity_table`.
    """
    P, iterations, params = PUBLISHED, results.iterations, results.params
    probe = float(results.summary["probe_error_mm"])
    rec = recovery.set_index("scheme")
    mech = floor_mechanism(error_summary)
    cause = (
        f"error sources '{mech.setting}' ({mech.note}; simulated, mean of {int(mech.worlds)} worlds, "
        "the paper's scheme without the outlier)"
    )
    defaults = error_summary.set_index("setting").loc["defaults"]
    f_rec, i_rec = _minimum(iterations, "paper_recovery", "forward_error_mm")
    b_rec, j_rec = _minimum(iterations, "paper_recovery", "backward_error_px")
    f_lit, i_lit = _minimum(iterations, "paper", "forward_error_mm")
    b_lit, j_lit = _minimum(iterations, "paper", "backward_error_px")
    k = params.outlier_iteration
    return [
        FidelityItem(
            "minimum forward error (section 4, abstract)",
            P["min_forward_error_mm"],
            f_rec,
            "mm",
            Mechanism(cause, float(mech.min_forward_mm)),
            note=f"endolab: the paper's recovery on the session, error sources off (the probe's own error is "
            f"{probe:.3g} mm of it); the literal plain least squares gives {f_lit:.3g} mm at iteration "
            f"{i_lit}, before the outlier",
        ),
        FidelityItem(
            "minimum forward error with every error source at its sourced default",
            P["min_forward_error_mm"],
            float(defaults.min_forward_mm),
            "mm",
            Mechanism(cause, float(mech.min_forward_mm)),
            note=f"simulated sessions (mean of {int(defaults.worlds)} worlds): probe landing on the dot, the "
            "webcam's calibration RMS, one tracker frame of pairing delay (defocus and highlights off: no "
            "source)",
        ),
        FidelityItem(
            "iteration of the minimum forward error (section 4)",
            P["min_error_iteration"],
            i_lit,
            "",
            Mechanism(
                "the paper's recovery (section 4: drop the outlier frame, restart from the last good "
                "estimate)",
                i_rec,
            ),
            note="endolab: the paper's scheme read literally (plain least squares keeps the wrong frame); "
            "the iteration of a minimum over a flat, noisy floor moves with the realisation",
        ),
        FidelityItem(
            "minimum backward error (section 4, abstract)",
            P["min_backward_error_px"],
            b_rec,
            "px",
            note=f"endolab: the paper's recovery on the session: one base image against a projection "
            f"through one measured pose, whose error at the camera sets the floor; the literal plain least "
            f"squares gives {b_lit:.3g} px at iteration {j_lit}",
        ),
        FidelityItem(
            "iteration of the minimum backward error (section 4)",
            P["min_error_iteration"],
            j_lit,
            "",
            Mechanism("the paper's recovery", j_rec),
            note="endolab: the literal plain least squares; the backward minimum is a chance crossing",
        ),
        FidelityItem(
            "the error falls back into range within a few iterations of the outlier (section 4)",
            True,
            bool(rec.loc["paper", "recovers_within_3"]),
            mechanism=Mechanism("the paper's recovery", bool(rec.loc["paper_recovery", "recovers_within_3"])),
            note=f"back within the outlier-free run's band by iteration {k + 3}; endolab: plain least "
            "squares (the wrong frame only dilutes as 1/N); reading A (restart only) behaves as it",
        ),
        *_input_items(iterations, params),
    ]
