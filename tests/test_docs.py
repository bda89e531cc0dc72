"""The documentation says what the code does, where the two could drift apart."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _network_sentence(text: str) -> str:
    """The sentence of docs/case-format.md on what a network grid is used for."""
    match = re.search(r"With `grid`,(.*?)\.\s", text, flags=re.S)
    assert match, "docs/case-format.md lost its sentence on the network grid"
    return match.group(1)


def test_case_format_and_readme_agree_that_screen_and_optimize_use_the_network():
    # issue 13, item 9: the case format said the optimiser plans a network case on its two-area
    # reduction, the README (and the code: tests/test_network_optimize.py) the network response
    sentence = _network_sentence((ROOT / "docs" / "case-format.md").read_text(encoding="utf-8"))
    assert "`advisor screen`" in sentence
    assert "`advisor optimize`" in sentence
    assert "network's frequency response" in sentence
    readme = " ".join((ROOT / "README.md").read_text(encoding="utf-8").split())
    assert "`advisor optimize` plans such a case on the same response" in readme


def test_readme_remedy_rows_of_delta_are_the_committed_report():
    # the README quotes three ranked changes of the packaged fleet's delta; they once drifted
    # (+26.2 MWh/day and 1,572 against the report's 26.26 and 1,576): each quoted row's cost a
    # day and energy must be the generated report's (reports/fleet-optimize.json, itself
    # checked against the code by tests/test_optimize.py)
    import json

    report = json.loads((ROOT / "reports" / "fleet-optimize.json").read_text(encoding="utf-8"))
    ranked = {i["rank"]: i for i in report["instructions"] if i["job"] == "delta"}
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    rows = re.findall(r"^delta\s+(\d+)\s*★?\s+(.*)$", readme, flags=re.M)
    assert len(rows) >= 3, "the README lost its rows of delta's changes"
    for rank, rest in rows:
        entry = ranked[int(rank)]
        assert rest.split()[-1] == f"{round(entry['cost_per_day']):,}", rest
        assert rest.startswith(entry["action"]), rest
        if entry["energy_mwh_per_day"] is not None and "MWh/day" in rest:
            assert f"+{entry['energy_mwh_per_day']:.1f} MWh/day" in rest, rest
