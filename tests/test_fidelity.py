"""The fidelity rule: verdicts computed from values, never typed; docs/fidelity.md from the tables."""

import math

import pandas as pd
import pytest

from endolab.errors import InputError
from endolab.experiments.fidelity import (
    AGREEMENT_FACTOR,
    VERDICTS,
    FidelityItem,
    Mechanism,
    agree,
    fidelity_markdown,
    fidelity_table,
    ratio,
    verdict,
)
from endolab.reproduce import FIDELITY_TABLES, write_fidelity_doc


def test_numbers_agree_within_the_factor_and_not_beyond():
    assert agree(4.9, 4.9 * AGREEMENT_FACTOR) and agree(4.9, 4.9 / AGREEMENT_FACTOR)
    assert not agree(4.9, 4.9 * AGREEMENT_FACTOR * 1.001) and not agree(4.9, 4.9 / AGREEMENT_FACTOR / 1.001)
    assert ratio(4.9, 61.2) == pytest.approx(12.49, abs=0.01)


def test_ranges_must_overlap_and_have_midpoints_within_the_factor():
    assert agree((2.4, 8.5), (1.9, 9.3))
    assert not agree((2.4, 8.5), (38.5, 96.3))  # Fig. 7 as first simulated: 12x apart
    assert not agree((1.0, 2.0), (2.1, 2.2))  # midpoints close, but the ranges do not overlap
    assert not agree((1.0, 2.0), (1.9, 6.0))  # overlap, midpoints 1.5 vs 3.95
    assert ratio((2.0, 4.0), (3.0, 9.0)) == pytest.approx(2.0)


def test_claims_agree_when_the_truth_values_match():
    assert agree(True, True) and agree(False, False) and not agree(True, False)
    assert math.isnan(ratio(True, False))


def test_the_verdict_follows_the_rule_in_order():
    def item(endolab, **kw):
        return FidelityItem("Fig. 7 mean", 4.9, endolab, "px", **kw)

    assert verdict(item(5.2)) == "reproduced"
    assert verdict(item(61.2)) == "differs"
    shown = item(61.2, mechanism=Mechanism("image-referenced Exp. 3", 6.6))
    assert verdict(shown) == "differs, mechanism shown"
    assert verdict(item(61.2, mechanism=Mechanism("a cause that does not explain it", 30.0))) == "differs"
    assert verdict(item(5.2, from_paper=True)) == "set from the paper"  # circular: agreement shows nothing
    human = FidelityItem("calibration time", 128.0, 0.0, "s", simulable=False, note="a person's time")
    assert verdict(human) == "not reproducible by simulation"
    assert set(VERDICTS) >= {verdict(item(5.2)), verdict(human)}


def test_items_refuse_values_of_different_kinds():
    with pytest.raises(InputError, match="compare values of one kind"):
        FidelityItem("x", 4.9, (1.0, 2.0))
    with pytest.raises(InputError, match="mechanism's value must be a number"):
        FidelityItem("x", 4.9, 6.0, mechanism=Mechanism("m", True))
    with pytest.raises(InputError, match="number, a \\(low, high\\) range or a bool claim"):
        FidelityItem("x", "4.9", 6.0)
    with pytest.raises(InputError, match="non-empty sequence"):
        fidelity_table([])


def test_the_table_and_the_document_carry_the_computed_verdicts(tmp_path):
    items = [
        FidelityItem(
            "Fig. 7 RMS range", (2.4, 8.5), (38.5, 96.3), "px", mechanism=Mechanism("F", (1.9, 9.3))
        ),
        FidelityItem("AX=BYC better in every layout", True, False),
    ]
    table = fidelity_table(items)
    assert list(table.verdict) == ["differs, mechanism shown", "differs"]
    assert table.endolab[0] == "38.5-96.3 px" and table.ratio[0] == pytest.approx(67.4 / 5.45, abs=0.01)
    md = fidelity_markdown({"Paper 000": table})
    assert "## The rule" in md and "AGREEMENT_FACTOR` (1.5)" in md and "| Fig. 7 RMS range |" in md
    assert "2 items: 1 differs, mechanism shown, 1 differs." in md
    # the document is written only when every paper's table is there
    figures, doc = tmp_path / "figures", tmp_path / "fidelity.md"
    figures.mkdir()
    assert "not written" in write_fidelity_doc(figures, doc) and not doc.exists()
    for name in FIDELITY_TABLES:
        table.to_csv(figures / f"{name}.csv", index=False)
    assert write_fidelity_doc(figures, doc).startswith("wrote")
    text = doc.read_text()
    assert all(title in text for title in FIDELITY_TABLES.values())
    assert text.count("| Fig. 7 RMS range |") == 3
    assert pd.read_csv(figures / "p001_fidelity.csv").verdict.tolist() == list(table.verdict)


def test_an_installed_endolab_writes_the_fidelity_doc_beside_the_tables(tmp_path, monkeypatch):
    import endolab.io.provenance as prov

    table = fidelity_table([FidelityItem("AX=BYC better in every layout", True, False)])
    figures = tmp_path / "figures"
    figures.mkdir()
    for name in FIDELITY_TABLES:
        table.to_csv(figures / f"{name}.csv", index=False)
    monkeypatch.setattr(prov, "_package_root", lambda: tmp_path / "site-packages")  # no .git: installed
    assert prov.checkout_root() is None
    assert write_fidelity_doc(figures) == f"wrote {figures / 'fidelity.md'}"
    assert (figures / "fidelity.md").is_file() and not (tmp_path / "docs").exists()
