"""The published reference columns: the split totals we derive match what the papers print."""

from __future__ import annotations

import pytest

from capbench.report.grid import mean_text
from capbench.report.paper import load_paper
from capbench.report.tables import build_report

# CaP Table VI's printed "Total" rows (CLIPort oracle termination, CLIPort no oracle,
# NL Planner, CaP), as reproduced in the multi-agent paper's appendix.
TABLE6_PRINTED_TOTALS = {
    "seen_attributes_seen_instructions": ("85.8%", "33.0%", "86.4%", "94.3%"),
    "unseen_attributes_seen_instructions": ("23.0%", "5.5%", "88.0%", "88.5%"),
    "unseen_attributes_unseen_instructions": ("0.7%", "0.0%", "64.0%", "71.0%"),
}


@pytest.mark.parametrize("split", sorted(TABLE6_PRINTED_TOTALS))
def test_table6_split_totals_match_the_printed_totals(split: str) -> None:
    report = build_report([], paper="table6")
    shown = []
    for column in report.paper_columns:
        mean, count = report.paper_split_mean(column, split)
        rows = len(report.rows_of(split))
        shown.append(mean_text(mean, count, rows).split(" ")[0])
    assert tuple(shown) == TABLE6_PRINTED_TOTALS[split]


def test_every_published_row_maps_to_a_template() -> None:
    for name in ("fig2", "table6"):
        paper = load_paper(name)
        assert len({row.key for row in paper.rows}) == len(paper.rows)
    assert len(load_paper("table6").rows) == 22 and len(load_paper("fig2").rows) == 6


def test_a_paired_comparison_with_no_shared_episode_has_no_p_value() -> None:
    from capbench.report.tables import PairStat
    from tests.report.synth import make_record

    base = [make_record("seen_attributes_seen_instructions", "pick_place", 0, "success",
                        strategy="cap", model="m")]
    other = make_record("seen_attributes_seen_instructions", "pick_place", 1, "failure",
                        strategy="cot", model="m")
    alone = PairStat.count(base, {other.id: other})
    assert (alone.pairs, alone.diff, alone.p_value) == (0, None, None)
    same = PairStat.count(base, {base[0].id: base[0]})
    assert (same.pairs, same.diff, same.p_value) == (1, 0.0, 1.0)
