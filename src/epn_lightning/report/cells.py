"""The text of the report's tables: number formats, Markdown cells and tables, CSV."""

import csv
import io
from collections.abc import Iterable, Sequence
from typing import Any, Final

DASH: Final[str] = "—"


def fmt(value: float) -> str:
    """Two decimals, as in the paper."""
    return f"{value:.2f}"


def _cell_text(text: str) -> str:
    """Make free text safe inside a Markdown table cell."""
    return " ".join(str(text).split()).replace("|", "\\|")


def _bold(text: str, on: bool) -> str:
    return f"**{text}**" if on else text


def _md(header: Sequence[str], body: Iterable[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    lines += ["| " + " | ".join(row) + " |" for row in body]
    return "\n".join(lines) + "\n"


def _csv(header: Sequence[str], body: Iterable[Sequence[Any]]) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(body)
    return buffer.getvalue()


def signed(value: float) -> str:
    """Two decimals with a sign; a value that rounds to zero is "+0.00", never "-0.00"."""
    return f"{round(value, 2) or 0.0:+.2f}"
