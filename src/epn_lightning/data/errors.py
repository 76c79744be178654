"""Errors raised for malformed raw input."""

from pathlib import Path


class DataFormatError(ValueError):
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
    ) -> None:
        self.path = Path(path)
        self.line = line
        self.column = column
        self.expected = expected
        self.found = found
        where = str(self.path)
        if line is not None:
            where += f", line {line}"
        if column is not None:
            where += f", column {column!s}"
        message = f"{where}: expected {expected}"
        if found is not None:
            message += f", found {found!r}"
        super().__init__(message)


class UnitsWarning(UserWarning):
    """Raw values whose magnitude suggests other units than the format prescribes."""
