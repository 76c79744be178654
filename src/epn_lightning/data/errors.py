"""Errors raised for malformed raw input."""

from pathlib import Path

from epn_lightning.errors import UserError


class DataFormatError(UserError, ValueError):
    """A raw file that cannot be read: names the file, row/line, column and what was expected.

    `line` is the 1-based line number in the file as a text editor shows it (the header is
    line 1 for CSV files). `column` is the column name (or 1-based index where files have none).
    """

    def __init__(
        self,
        path: str | Path,
        expected: str,
        line: int | None = None,
        column: str | int | None = None,
        found: str | None = None,
        hint: str | None = None,
    ) -> None:
        self.path = Path(path)
        self.line = line
        self.column = column
        where = str(self.path)
        if line is not None:
            where += f", line {line}"
        if column is not None:
            where += f", column {column!s}"
        super().__init__(where, expected, found=None if found is None else repr(found), hint=hint)
        self.found = found


class UnitsWarning(UserWarning):
    """Raw values whose magnitude suggests other units than the format prescribes."""


class SkippedFileWarning(UserWarning):
    """A file in the data directory that is not a trajectory file of the chosen format."""


class PlausibilityWarning(UserWarning):
    """Raw values that are readable but suspicious (counted in prepare_summary.json)."""
