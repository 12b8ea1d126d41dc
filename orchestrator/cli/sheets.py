"""Tables as data (`Sheet`), drawn for a terminal of any width, as Markdown, or as CSV.

A terminal table never cuts a number: each column is at least as wide as its
longest value (text columns may break at spaces), and a sheet too wide for the
terminal is drawn as several tables, each repeating the key columns, rather
than squeezed until rich truncates cells to ``59…``.
"""

from __future__ import annotations

import csv
import enum
import io
from collections.abc import Sequence
from dataclasses import dataclass, field

from rich.console import Console
from rich.table import Table
from rich.text import Text


class Format(enum.StrEnum):
    table = "table"
    csv = "csv"
    json = "json"
    markdown = "markdown"


@dataclass(frozen=True)
class Column:
    header: str
    justify: str = "right"
    wrap: bool = False  # a label that may break at spaces; a number never does


@dataclass
class Sheet:
    """A titled table of text cells; a cell is a str or (str, rich style)."""

    title: str
    columns: list[Column]
    rows: list[list] = field(default_factory=list)
    caption: str = ""
    keys: int = 1  # leading columns repeated in each part of a sheet split to fit
    sections: set[int] = field(default_factory=set)  # a line after these rows

    def add(self, *cells, section: bool = False) -> None:
        if len(cells) != len(self.columns):
            raise ValueError(f"{len(cells)} cells for {len(self.columns)} columns")
        self.rows.append(list(cells))
        if section:
            self.sections.add(len(self.rows) - 1)


def _text(cell) -> str:
    return cell[0] if isinstance(cell, tuple) else cell


def _longest_word(text: str) -> int:
    return max((len(word) for word in text.split()), default=0)


def _bounds(sheet: Sheet, c: int) -> tuple[int, int]:
    """(narrowest, natural) width of column c: never below its longest value (or, for a
    text column, its longest word) nor its header's longest word."""
    col = sheet.columns[c]
    cells = [_text(row[c]) for row in sheet.rows]
    longest = _longest_word if col.wrap else len
    narrowest = max([_longest_word(col.header), *(longest(cell) for cell in cells)])
    natural = max([len(col.header), *(len(cell) for cell in cells)])
    return narrowest, natural


def _overhead(columns: int) -> int:
    return 3 * columns + 1  # rich's default box: a rule between and around columns, padding 1


def _widths(sheet: Sheet, which: Sequence[int], width: int) -> list[int] | None:
    """Column widths that fit ``width``, narrowing the widest column that can give first;
    None if even the narrowest widths do not fit."""
    bounds = [_bounds(sheet, c) for c in which]
    widths = [natural for _, natural in bounds]
    excess = sum(widths) + _overhead(len(which)) - width
    if sum(lo for lo, _ in bounds) + _overhead(len(which)) > width:
        return None
    while excess > 0:
        i = max(range(len(widths)), key=lambda i: widths[i] - bounds[i][0])
        widths[i] -= 1
        excess -= 1
    return widths


def _table(sheet: Sheet, which: Sequence[int], widths: Sequence[int], title: str) -> Table:
    table = Table(title=title or None, header_style="bold", caption=sheet.caption or None)
    for c, width in zip(which, widths, strict=True):
        col = sheet.columns[c]
        # a fixed width, at least the longest value: rich neither cuts nor squeezes it
        table.add_column(col.header, justify=col.justify, width=width, overflow="fold")
    for i, row in enumerate(sheet.rows):
        cells = [row[c] for c in which]
        table.add_row(*(Text(c[0], style=c[1]) if isinstance(c, tuple) else c for c in cells))
        if i in sheet.sections and i < len(sheet.rows) - 1:
            table.add_section()
    return table


def fit(sheet: Sheet, width: int) -> list[Table]:
    """The sheet as one rich table if it fits ``width``, else as several, each holding the
    key columns and as many of the others (in order) as fit."""
    everything = list(range(len(sheet.columns)))
    widths = _widths(sheet, everything, width)
    if widths is not None:
        return [_table(sheet, everything, widths, sheet.title)]
    keys, rest = everything[: sheet.keys], everything[sheet.keys :]
    parts: list[list[int]] = []
    for c in rest:
        if parts and _widths(sheet, keys + parts[-1] + [c], width) is not None:
            parts[-1].append(c)
        else:
            parts.append([c])
    tables = []
    for n, part in enumerate(parts, 1):
        which = keys + part  # too narrow a terminal for even one column beside the keys: natural
        widths = _widths(sheet, which, width) or [_bounds(sheet, c)[1] for c in which]
        tables.append(_table(sheet, which, widths, f"{sheet.title} ({n} of {len(parts)})"))
    return tables


def print_sheets(sheets: Sequence[Sheet], console: Console | None = None) -> None:
    console = console or Console()
    for sheet in sheets:
        for table in fit(sheet, console.width):
            console.print(table)


def _md_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def markdown(sheets: Sequence[Sheet], heading: str = "") -> str:
    """GitHub-flavoured Markdown: a heading per sheet, a pipe table, its caption in italics."""
    out = [f"## {heading}\n"] if heading else []
    for sheet in sheets:
        if sheet.title:
            out.append(f"### {_md_cell(sheet.title)}\n")
        out.append("| " + " | ".join(_md_cell(c.header) for c in sheet.columns) + " |")
        align = {"right": "---:", "center": ":---:"}
        out.append("|" + "|".join(align.get(c.justify, ":---") for c in sheet.columns) + "|")
        for row in sheet.rows:
            out.append("| " + " | ".join(_md_cell(_text(cell)) for cell in row) + " |")
        if sheet.caption:
            out.append(f"\n*{_md_cell(sheet.caption)}*")
        out.append("")
    return "\n".join(out)


def csv_text(header: Sequence[str], rows: Sequence[Sequence]) -> str:
    """CSV with a header row; None is an empty cell, floats keep full precision."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(header)
    for row in rows:
        writer.writerow(["" if v is None else repr(v) if isinstance(v, float) else v for v in row])
    return buffer.getvalue()
