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
