"""The README's "The thesis, reproduced" counts are the JSON's, not typed by hand; and what counts as reproduced."""

from __future__ import annotations

import json

import pytest
from support import ROOT

from gridswarm.coordinator.thesis.summary import BEGIN, END, chapter_lines, reproduces, section

DOCS = ROOT / "docs" / "thesis"


def test_the_readme_block_is_generated_from_the_committed_json() -> None:
    readme = (ROOT / "README.md").read_text()
    block = readme[readme.index(BEGIN) : readme.index(END) + len(END)]
    assert block == section(DOCS, "docs/thesis"), "run `gridswarm reproduce-summary docs/thesis`"


def test_every_committed_row_has_a_kind_and_a_runner() -> None:
    for chapter in ("ch2", "ch3", "ch4"):
        rows = json.loads((DOCS / f"{chapter}.json").read_text())
        assert rows and all(r["kind"] in {"reproduction", "check", "extra"} and r["runner"] for r in rows)
        # a check is no thesis number: its expected value lives in the note
        assert all(r["thesis"] is None for r in rows if r["kind"] == "check")


@pytest.mark.parametrize(("thesis", "ours", "want"), [
    (0.06, 0.0559, True),  # within one unit of the printed 0.06
    (-3.12, -3.1172, True),
    (750.4472, 748.98, True),  # 0.2 %
    (2.67, 1.995, False),
    (40.0, 85.3, False),
    (0.0, 0.479, False),
])
def test_what_counts_as_reproduced(thesis: float, ours: float, want: bool) -> None:
    assert reproduces(thesis, ours) is want


def test_a_missed_value_is_listed_with_both_numbers() -> None:
    rows = [{"experiment": "E", "quantity": "q", "thesis": 2.5, "ours": 0.51, "reading": "r", "unit": "%",
             "kind": "reproduction", "runner": "engine"},
            {"experiment": "E", "quantity": "p", "thesis": 8.4453, "ours": 8.434, "reading": "r", "unit": "MW",
             "kind": "reproduction", "runner": "engine"}]
    text = "\n".join(chapter_lines("ch3", rows))
    assert "**1 of 2**" in text and "thesis 2.5, ours 0.51 %" in text
