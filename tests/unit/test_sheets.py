"""Terminal tables (orchestrator/cli/sheets.py): any sheet fits any width from 40 columns,
with every value whole, split into parts that repeat the key column when it must."""

from __future__ import annotations

import io

from hypothesis import given, settings
from hypothesis import strategies as st
from rich.console import Console

from swarm.orchestrator.cli.sheets import Column, Sheet, fit, markdown, print_sheets

numbers = st.one_of(
    st.integers(-(10**9), 10**9).map(str), st.floats(-1e6, 1e6).map(lambda x: f"{x:.3f}")
)
words = st.text("abcdefghij", min_size=1, max_size=9)


@st.composite
def sheets(draw):
    n = draw(st.integers(1, 14))
    heads = [" ".join(draw(st.lists(words, min_size=1, max_size=3))) for _ in range(n)]
    label = Column(heads[0], "left", wrap=True)
    sheet = Sheet(draw(st.text("abc ", max_size=90)), [label] + [Column(h) for h in heads[1:]])
    for _ in range(draw(st.integers(1, 6))):
        name = " ".join(draw(st.lists(words, min_size=1, max_size=4)))
        sheet.add(name, *(draw(numbers) for _ in heads[1:]))
    return sheet


def render(sheet: Sheet, width: int) -> str:
    out = io.StringIO()
    print_sheets([sheet], Console(file=out, width=width, color_system=None))
    return out.getvalue()


@settings(max_examples=150, deadline=None)
@given(sheets(), st.integers(40, 200))
def test_every_sheet_fits_and_keeps_every_value_whole(sheet, width):
    text = render(sheet, width)
    assert max(len(line) for line in text.splitlines()) <= width
    assert "…" not in text
    for row in sheet.rows:
        for cell in row[1:]:
            assert f" {cell} " in text
    parts = fit(sheet, width)
    shown = [c.header for table in parts for c in table.columns[1:]]
    assert shown == [c.header for c in sheet.columns[1:]]  # each once, in order
    assert all(table.columns[0].header == sheet.columns[0].header for table in parts)


def test_a_wide_sheet_is_one_table_on_a_wide_terminal_and_parts_on_a_narrow_one():
    sheet = Sheet("messages", [Column("robot")] + [Column(f"counter {i}") for i in range(12)])
    sheet.add("all", *(str(10**6 + i) for i in range(12)))
    assert len(fit(sheet, 200)) == 1
    parts = fit(sheet, 80)
    assert len(parts) == 2 and parts[0].title == "messages (1 of 2)"


def test_markdown_is_a_pipe_table_with_escaped_cells():
    sheet = Sheet("t", [Column("a", "left"), Column("b")], caption="why")
    sheet.add("x|y", ("3", "green"))
    assert markdown([sheet]).splitlines() == [
        "### t",
        "",
        "| a | b |",
        "|:---|---:|",
        "| x\\|y | 3 |",
        "",
        "*why*",
    ]
