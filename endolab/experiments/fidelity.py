"""Fidelity tables: each notebook's numbers beside its paper's, with a verdict computed by one rule.

Every paper notebook ends with a table of :class:`FidelityItem` rows (``item | paper | endolab | ratio |
verdict | mechanism``) built from the numbers it computed in the same run, and ``make reproduce``
collects the three into ``docs/fidelity.md`` (:func:`fidelity_markdown`). The verdict is never typed:
:func:`verdict` derives it from the values, so a change in the simulator changes the verdict with it.

The rule
--------
An item compares the paper's value with endolab's. Values are of one of three kinds:

* a **number** (a mean, an RMS): the two *agree* if ``endolab / paper`` lies within
  ``[1 / AGREEMENT_FACTOR, AGREEMENT_FACTOR]``;
* a **range** ``(low, high)``: the two agree if the ranges overlap and the ratio of their midpoints lies
  within the same band;
* a **claim** (a statement the paper makes, ``True`` where it holds): they agree if endolab's run finds
  the same truth value.

The verdict is then, in this order:

1. ``"not reproducible by simulation"`` -- the item measures something the simulator does not model
   (a person's time, a real camera's sharpness); the item says why (``note``);
2. ``"set from the paper"`` -- endolab's value is an input taken from the paper (circular: agreement
   shows nothing), and the item says where it is set;
3. ``"reproduced"`` -- the values agree;
4. ``"differs, mechanism shown"`` -- they do not agree, but the item names a *mechanism*: a variant
   computed in the same run that changes one stated cause, and the variant's value agrees with the
   paper's (the difference is explained by that cause, shown rather than argued);
5. ``"differs"`` -- neither; the notebook's prose must say what is known.

:data:`AGREEMENT_FACTOR` is a factor that separates "the same effect at the same scale" from "a
different regime", chosen before any number was compared and the same for every paper.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import pandas as pd

from ..errors import InputError

__all__ = [
    "AGREEMENT_FACTOR",
    "VERDICTS",
    "Mechanism",
    "FidelityItem",
    "agree",
    "ratio",
    "verdict",
    "fidelity_table",
    "fidelity_markdown",
]

#: The largest factor between two values (or range midpoints) that still counts as agreement.
AGREEMENT_FACTOR = 1.5

#: Every verdict :func:`verdict` can give, in the rule's order.
VERDICTS = (
    "not reproducible by simulation",
    "set from the paper",
    "reproduced",
    "differs, mechanism shown",
    "differs",
)

_KINDS = ("number", "range", "claim")


@dataclass(frozen=True)
class Mechanism:
    """A variant computed in the same run that changes one stated cause.

    Attributes
    ----------
    cause : str
        What the variant changes, in words (e.g. ``"Exp. 3 read as image-referenced (paper reading)"``).
    value : float, tuple of float, or bool
        The variant's value, of the item's kind.
    """

    cause: str
    value: object


@dataclass(frozen=True)
class FidelityItem:
    """One row of a fidelity table.

    Attributes
    ----------
    item : str
        What is compared, with the paper's section, table or figure (``"Fig. 7 RMS mean (Exp. 3)"``).
    paper : float, tuple of float, or bool
        The published value: a number, a ``(low, high)`` range, or a claim (True: the paper states it).
    endolab : float, tuple of float, or bool
        endolab's value from this run, of the same kind.
    unit : str
        Unit of numbers and ranges (``"px"``, ``"mm"``, ``""`` for claims).
    mechanism : Mechanism, optional
        The variant that tests the explanation of a difference.
    simulable : bool
        False: the item measures what the simulator does not model (say why in ``note``).
    from_paper : bool
        True: endolab's value is an input taken from the paper (say where in ``note``).
    note : str
        One sentence: where the value is computed, or why it cannot be.
    """

    item: str
    paper: object
    endolab: object
    unit: str = ""
    mechanism: Mechanism | None = None
    simulable: bool = True
    from_paper: bool = False
    note: str = ""

    def __post_init__(self):
        if not isinstance(self.item, str) or not self.item:
            raise InputError(f"item must be a non-empty description; got {self.item!r}")
        kind = _kind(self.paper, "paper")
        if self.simulable and _kind(self.endolab, "endolab") != kind:
            raise InputError(
                f"{self.item}: paper is a {kind} but endolab is a {_kind(self.endolab, 'endolab')}; "
                "compare values of one kind"
            )
        if self.mechanism is not None and _kind(self.mechanism.value, "mechanism.value") != kind:
            raise InputError(f"{self.item}: the mechanism's value must be a {kind}, as the paper's")

    @property
    def kind(self) -> str:
        """``"number"``, ``"range"`` or ``"claim"``."""
        return _kind(self.paper, "paper")


def _kind(value, name: str) -> str:
    if isinstance(value, bool):
        return "claim"
    if isinstance(value, (int, float)):
        return "number"
    if isinstance(value, Sequence) and not isinstance(value, str) and len(value) == 2:
        if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
            return "range"
    raise InputError(f"{name} must be a number, a (low, high) range or a bool claim; got {value!r}")


def _midpoint(value) -> float:
    lo, hi = sorted(float(v) for v in value)
    return 0.5 * (lo + hi)


def ratio(paper, endolab) -> float:
    """``endolab / paper`` (numbers) or the ratio of the range midpoints; NaN for claims."""
    kind = _kind(paper, "paper")
    if kind == "claim":
        return math.nan
    p, e = (float(paper), float(endolab)) if kind == "number" else (_midpoint(paper), _midpoint(endolab))
    return e / p if p != 0 else math.nan


def agree(paper, endolab) -> bool:
    """Whether two values of one kind agree under the rule of the module docstring."""
    kind = _kind(paper, "paper")
    if _kind(endolab, "endolab") != kind:
        raise InputError(f"cannot compare a {kind} with a {_kind(endolab, 'endolab')}")
    if kind == "claim":
        return bool(paper) == bool(endolab)
    r = ratio(paper, endolab)
    in_band = math.isfinite(r) and 1.0 / AGREEMENT_FACTOR <= r <= AGREEMENT_FACTOR
    if kind == "number":
        return in_band
    (p_lo, p_hi), (e_lo, e_hi) = sorted(map(float, paper)), sorted(map(float, endolab))
    return in_band and e_lo <= p_hi and p_lo <= e_hi


def verdict(item: FidelityItem) -> str:
    """The item's verdict (one of :data:`VERDICTS`), by the rule of the module docstring."""
    if not item.simulable:
        return VERDICTS[0]
    if item.from_paper:
        return VERDICTS[1]
    if agree(item.paper, item.endolab):
        return VERDICTS[2]
    if item.mechanism is not None and agree(item.paper, item.mechanism.value):
        return VERDICTS[3]
    return VERDICTS[4]


def _show(value, unit: str) -> str:
    if isinstance(value, bool):
        return "holds" if value else "does not hold"
    if isinstance(value, (int, float)):
        return f"{float(value):.4g} {unit}".strip()
    lo, hi = sorted(float(v) for v in value)
    return f"{lo:.4g}-{hi:.4g} {unit}".strip()


def fidelity_table(items: Sequence[FidelityItem]) -> pd.DataFrame:
    """The fidelity table of ``items``: one row each, the verdict computed.

    Returns
    -------
    pandas.DataFrame
        Columns ``item``, ``paper``, ``endolab``, ``ratio`` (endolab / paper; empty for claims),
        ``verdict``, ``mechanism`` (the cause and the variant's value, when given), ``note``.
    """
    if not items or not all(isinstance(i, FidelityItem) for i in items):
        raise InputError("items must be a non-empty sequence of FidelityItem")
    rows = []
    for it in items:
        r = ratio(it.paper, it.endolab) if it.simulable else math.nan
        mech = "" if it.mechanism is None else f"{it.mechanism.cause}: {_show(it.mechanism.value, it.unit)}"
        rows.append(
            {
                "item": it.item,
                "paper": _show(it.paper, it.unit),
                "endolab": _show(it.endolab, it.unit) if it.simulable else "",
                "ratio": round(r, 3) if math.isfinite(r) else None,
                "verdict": verdict(it),
                "mechanism": mech,
                "note": it.note,
            }
        )
    return pd.DataFrame(rows)


def fidelity_markdown(tables: dict[str, pd.DataFrame], *, rule: str | None = None) -> str:
    """``docs/fidelity.md``: the rule, then one table per paper (``{title: fidelity_table(...)}``).

    The text is a pure function of the tables, so the committed file changes only when a result does.
    """
    if not tables:
        raise InputError("tables must hold at least one paper's fidelity table")
    doc = (__doc__ or "").split("The rule\n--------\n", 1)[-1]
    out = [
        "# Fidelity of the three reproductions",
        "",
        "Generated by `make reproduce` from the fidelity tables the paper notebooks save "
        "(`figures/*_fidelity.csv`); do not edit by hand. Each verdict is computed by the rule below "
        "(`endolab.experiments.fidelity`), never typed.",
        "",
        "## The rule",
        "",
        (rule or doc).strip().replace(":data:`AGREEMENT_FACTOR`", f"`AGREEMENT_FACTOR` ({AGREEMENT_FACTOR})"),
        "",
    ]
    for title, table in tables.items():
        counts = table["verdict"].value_counts()
        summary = ", ".join(f"{counts[v]} {v}" for v in VERDICTS if v in counts)
        out += [f"## {title}", "", f"{len(table)} items: {summary}.", "", _markdown(table), ""]
    return "\n".join(out).rstrip() + "\n"


def _markdown(table: pd.DataFrame) -> str:
    cols = ["item", "paper", "endolab", "ratio", "verdict", "mechanism", "note"]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for rec in table.to_dict("records"):
        cells = []
        for c in cols:
            v = rec.get(c)
            v = "" if v is None or (isinstance(v, float) and math.isnan(v)) else v
            cells.append(str(v).replace("|", "\\|"))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
