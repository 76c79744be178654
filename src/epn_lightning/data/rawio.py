"""Shared file access and parsing for the raw-data readers (NGSIM, highD); the checks on the
parsed values are in data/rawchecks.py.

Files are parsed with pandas' C engine in one pass. Problems are located after the fact with
numpy over the raw bytes (line starts, field counts), so the fast path never loops over rows
in Python and the slow diagnosis only runs when something is wrong. Every problem raises
`DataFormatError` naming the file, the 1-based line as an editor shows it, the column and what
was expected.
"""

import contextlib
import gzip
import io
import os
import warnings
import zlib
from collections.abc import Callable, Iterator, Sequence
from contextvars import ContextVar
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from epn_lightning.data.errors import DataFormatError, SkippedFileWarning
from epn_lightning.errors import InputFileError

GZIP_MAGIC = b"\x1f\x8b"
FLOAT32_MAX = float(np.finfo(np.float32).max)
"""Values beyond this become inf in the float32 sample cache, so the readers refuse them."""
UTF16_MARKS: tuple[bytes, ...] = (b"\xff\xfe", b"\xfe\xff")
"""Byte-order marks of UTF-16 text (little, big endian)."""
_NL, _CR, _SPACE, _TAB, _COMMA, _QUOTE = 10, 13, 32, 9, 44, 34

FileProgress = Callable[[Sequence[Path], int], None]
"""Told by a reader after it has read and checked raw files: those files and the rows they held."""
_file_progress: ContextVar[FileProgress | None] = ContextVar("file_progress", default=None)


@contextlib.contextmanager
def reporting_files(callback: FileProgress) -> Iterator[None]:
    """Within the block, every reader calls `callback` after each file (a highD recording: its
    three files) it has read and checked (`epn-prepare`'s progress bar)."""
    token = _file_progress.set(callback)
    try:
        yield
    finally:
        _file_progress.reset(token)


def files_read(paths: Sequence[Path], rows: int) -> None:
    """What a reader reports after `paths` (`rows` rows) are read; nothing outside `reporting_files`."""
    callback = _file_progress.get()
    if callback is not None:
        callback(paths, rows)


def read_bytes(path: Path) -> bytes:
    """The file's bytes, gunzipped when it starts with the gzip magic number."""
    raw = Path(path).read_bytes()
    if not raw.startswith(GZIP_MAGIC):
        return raw
    try:
        return gzip.decompress(raw)
    except (EOFError, OSError, zlib.error) as err:
        raise DataFormatError(
            path, "a complete gzip stream", found=f"a damaged or truncated file ({err})"
        ) from err


def files_under(root: Path) -> list[Path]:
    """Every file under the directory `root`, sorted, following symbolic links. Nothing is left
    out silently: an unreadable directory, or a link back to a directory above it (a loop), is
    an InputFileError naming it; a dangling link is skipped with a SkippedFileWarning."""
    root = Path(root)
    visited: dict[tuple[int, int], Path] = {}
    files: list[Path] = []
    pending = [root]
    while pending:
        folder = pending.pop()
        try:
            info = folder.stat()
            entries = sorted(os.scandir(folder), key=lambda e: e.name)
        except OSError as error:
            reason = (error.strerror or type(error).__name__).lower()
            raise InputFileError(folder, "a readable directory under data.root", found=reason) from None
        key = (info.st_dev, info.st_ino)
        if key in visited:
            raise InputFileError(
                folder,
                "each directory under data.root once (no symbolic-link loops)",
                found=f"the directory {visited[key]} again",
                hint="remove the link, or point data.root at the recordings themselves",
            )
        visited[key] = folder
        for entry in entries:
            path = Path(entry.path)
            try:
                is_dir, is_file = entry.is_dir(), entry.is_file()
            except OSError as error:  # a link to itself (ELOOP), an unreadable target
                reason = (error.strerror or type(error).__name__).lower()
                raise InputFileError(
                    path, "a readable file or directory under data.root", found=reason
                ) from None
            if is_dir:
                pending.append(path)
            elif is_file:
                files.append(path)
            elif entry.is_symlink():
                warnings.warn(f"{path}: skipped, a symbolic link to nothing", SkippedFileWarning, 2)
    return sorted(files)


def head_bytes(path: Path, size: int = 65536) -> bytes | None:
    """The first `size` bytes of the file's content, gunzipped; None for a gzip file that
    cannot be decompressed that far (the full read then reports it precisely)."""
    with open(path, "rb") as handle:
        raw = handle.read(size)
    if not raw.startswith(GZIP_MAGIC):
        return raw
    try:
        with gzip.open(path, "rb") as handle:
            return handle.read(size)
    except (EOFError, OSError, zlib.error):
        return None


def file_stem(path: Path) -> str:
    """File name without `.gz` and then without its data suffix (`.txt`, `.csv`)."""
    name = Path(path).name
    if name.endswith(".gz"):
        name = name[:-3]
    return Path(name).stem


def first_line(raw: bytes) -> str:
    """The first non-blank line, decoded, without surrounding whitespace or a byte-order mark."""
    for chunk in raw[:65536].splitlines():
        if chunk.strip():
            return chunk.decode("utf-8", errors="replace").lstrip("\ufeff").strip()
    return ""


@dataclass(frozen=True)
class _LineIndex:
    starts: np.ndarray  # (L,) byte offset of each physical line
    ends: np.ndarray  # (L,) byte offset of its terminating newline (or end of data)
    counts: np.ndarray  # (L,) number of fields; 0 for a blank line


def _line_index(raw: bytes, sep: str | None) -> _LineIndex:
    """Per physical line: byte range and field count (whitespace tokens or separated fields)."""
    buf = np.frombuffer(raw, dtype=np.uint8)  # (N,)
    is_nl = buf == _NL
    ends = np.flatnonzero(is_nl)
    if buf.size and buf[-1] != _NL:
        ends = np.append(ends, buf.size)
    starts = np.concatenate(([0], ends[:-1] + 1)).astype(np.int64)
    is_ws = is_nl | (buf == _SPACE) | (buf == _TAB) | (buf == _CR)
    tok = ~is_ws
    tok[1:] &= is_ws[:-1]
    tokens_before = np.searchsorted(np.flatnonzero(tok), ends)
    tokens = np.diff(tokens_before, prepend=0)  # (L,) whitespace tokens per line
    if sep is None:
        return _LineIndex(starts, ends, tokens)
    is_sep = buf == ord(sep)
    if _QUOTE in buf:
        is_sep &= (np.cumsum(buf == _QUOTE, dtype=np.uint8) & 1) == 0  # parity survives wrap-around
    seps = np.diff(np.searchsorted(np.flatnonzero(is_sep), ends), prepend=0)
    counts = np.where((tokens > 0) | (seps > 0), seps + 1, 0)
    return _LineIndex(starts, ends, counts)


@dataclass
class TextSource:
    """A raw text table: its bytes, separator (None = whitespace) and whether it has a header."""

    path: Path
    raw: bytes
    sep: str | None
    header: bool
    rows: int | None = None  # data rows pandas read, set by `read_table`
    _index: _LineIndex | None = field(default=None, repr=False)

    def index(self) -> _LineIndex:
        if self._index is None:
            self._index = _line_index(self.raw, self.sep)
        return self._index

    def content_lines(self) -> np.ndarray:
        """0-based physical line numbers of non-blank lines (header first when there is one)."""
        return np.flatnonzero(self.index().counts > 0)

    def data_lines(self) -> np.ndarray:
        """1-based line numbers of the data rows, in the order pandas returns them."""
        lines = self.content_lines()
        return (lines[1:] if self.header else lines) + 1

    def row_line(self, row: int) -> int | None:
        """1-based line of data row `row`; None where pandas and the line scan disagree
        (a quoted field spanning lines)."""
        lines = self.data_lines()
        if self.rows is not None and lines.size != self.rows:
            return None
        return int(lines[row])

    def where(self, row: int) -> str:
        """'line N' for data row `row` (or 'data row N' where lines are unknown)."""
        line = self.row_line(row)
        return f"line {line}" if line is not None else f"data row {row + 1}"

    def line_text(self, line: int) -> str:
        idx = self.index()
        raw = self.raw[int(idx.starts[line - 1]) : int(idx.ends[line - 1])]
        return raw.decode("utf-8", errors="replace").rstrip("\r")

    def token(self, row: int, position: int) -> str:
        """The raw text of field `position` (0-based) on data row `row`."""
        line = self.row_line(row)
        if line is None:
            return ""
        text = self.line_text(line)
        fields = text.split() if self.sep is None else text.split(self.sep)
        return fields[position].strip() if position < len(fields) else ""

    def error(self, row: int, column: str, expected: str, found: str | None = None) -> DataFormatError:
        line = self.row_line(row)
        if line is None:
            expected = f"(data row {row + 1}) {expected}"
        return DataFormatError(self.path, expected, line=line, column=column, found=found)


def check_field_counts(src: TextSource, names: Sequence[str]) -> None:
    """Raise at the first line whose field count differs from len(names)."""
    idx = src.index()
    lines = src.content_lines()
    if src.header:
        header_count = int(idx.counts[lines[0]])
        if header_count != len(names):
            raise DataFormatError(
                src.path,
                f"{len(names)} header fields",
                line=int(lines[0]) + 1,
                found=f"{header_count} fields",
            )
        lines = lines[1:]
    counts = idx.counts[lines]
    bad = np.flatnonzero(counts != len(names))
    if bad.size == 0:
        return
    k = int(bad[0])
    count, line = int(counts[k]), int(lines[k]) + 1
    column = names[count] if count < len(names) else f"{len(names) + 1} (beyond the last column {names[-1]})"
    expected = f"{len(names)} fields"
    if count < len(names) and k == counts.size - 1:
        expected += " (the last line is truncated: the file looks incomplete)"
    raise DataFormatError(src.path, expected, line=line, column=column, found=f"{count} fields")


def read_table(src: TextSource, names: Sequence[str] | None, what: str) -> pd.DataFrame:
    """Parse `src` with pandas; `names` for header-less files. Checks field counts, not values.

    Columns keep pandas' inferred dtypes (object where a token is not numeric); the index is
    the 0-based data row, so `src.row_line(row)` finds the line of any row.
    """
    if not src.raw.strip():
        raise DataFormatError(src.path, what, line=1, found="an empty file")
    if src.raw.startswith(UTF16_MARKS) or b"\x00" in src.raw:
        raise not_utf8(src, names)  # NUL bytes are valid UTF-8: UTF-16 without a byte-order mark
    sep = r"\s+" if src.sep is None else src.sep
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", pd.errors.DtypeWarning)
            frame = pd.read_csv(io.BytesIO(src.raw), sep=sep, header=0 if src.header else None)
    except UnicodeDecodeError as err:
        raise not_utf8(src, names) from err
    except pd.errors.ParserError as err:
        check_field_counts(src, names if names is not None else _header_names(src))
        raise DataFormatError(src.path, what, found=str(err).strip()) from err
    except pd.errors.EmptyDataError as err:
        raise DataFormatError(src.path, what, line=1, found="an empty file") from err
    header = list(frame.columns) if src.header else list(names or ())
    if frame.shape[1] != len(header) or frame.iloc[:, -1].isna().any():
        check_field_counts(src, header)  # a short line leaves NaN in the last column
    if src.header and frame.empty:
        raise DataFormatError(src.path, f"{what}: data rows after the header", line=2, found="no rows")
    frame.columns = [str(c).lstrip("\ufeff").strip() for c in header]
    src.rows = len(frame)
    return frame


def not_utf8(src: TextSource, names: Sequence[str] | None = None) -> DataFormatError:
    """The error for a file that is not UTF-8 text: UTF-16 (a byte-order mark) on line 1, else
    the line and column (`names`, or the header's) of the first NUL byte or byte that is not
    UTF-8. Only called on the error path: it decodes the whole file."""
    raw = src.raw
    hint = "save the file as UTF-8 (or ASCII) text; bytes that are not text mean a damaged copy"
    if raw.startswith(UTF16_MARKS):
        mark = raw[:2].hex(" ").upper()
        return DataFormatError(
            src.path, "UTF-8 text", line=1, found=f"UTF-16 text (byte-order mark {mark})", hint=hint
        )
    offsets = [raw.find(b"\x00")] if b"\x00" in raw else []
    try:
        raw.decode("utf-8")
    except UnicodeDecodeError as err:
        offsets.append(err.start)
    if not offsets:
        return DataFormatError(src.path, "UTF-8 text", found="bytes pandas could not decode", hint=hint)
    offset = min(offsets)
    line_start = raw.rfind(b"\n", 0, offset) + 1
    line = raw.count(b"\n", 0, offset) + 1
    prefix = raw[line_start:offset]
    if src.sep is None:
        field_index = len(prefix.split()) - (1 if prefix[-1:] and not prefix[-1:].isspace() else 0)
    else:
        field_index = prefix.count(src.sep.encode())
    header = list(names) if names is not None else (_header_names(src) if src.header and line > 1 else [])
    column: str | int = header[field_index] if field_index < len(header) else field_index + 1
    found = f"byte 0x{raw[offset]:02X} at byte offset {offset}, not UTF-8 text"
    if raw[:4096].count(b"\x00") * 4 > len(raw[:4096]):
        found += " (NUL bytes throughout: UTF-16 text?)"
    return DataFormatError(src.path, "UTF-8 text", line=line, column=column, found=found, hint=hint)


def _header_names(src: TextSource) -> list[str]:
    text = first_line(src.raw)
    return [t.strip() for t in (text.split() if src.sep is None else text.split(src.sep))]
