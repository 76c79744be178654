"""How the console scripts speak: the project's own warnings as one `<prog>: warning: <message>`
line on stderr, without a source path (and in the run's log file), and the known third-party
warnings and tips of a default run filtered by name, each with the reason it is harmless.

Every console script calls `setup_console(prog)` at the start of its work, and those that run a
Trainer call `lightning_logs_once()` after importing Lightning. This module imports no
torch, Lightning or wandb: warning filters match by message, category and module name, and logging
filters attach to logger names before those packages create them.
"""

from __future__ import annotations

import logging
import re
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

PACKAGE_DIR = Path(__file__).resolve().parent
PACKAGE = __name__.split(".")[0]


@dataclass(frozen=True)
class WarningFilter:
    """A third-party `warnings.warn` that is ignored: `message` (a regex matched at the start of
    the text), its category, the module it is issued from, and why it is harmless."""

    message: str
    category: type[Warning]
    module: str
    why: str


@dataclass(frozen=True)
class LogFilter:
    """A third-party log record that is dropped: the logger that emits it, a regex matched at the
    start of its message, and why it is harmless."""

    logger: str
    message: str
    why: str


WARNING_FILTERS: tuple[WarningFilter, ...] = (
    WarningFilter(
        message=r"`isinstance\(treespec, LeafSpec\)` is deprecated",
        category=FutureWarning,
        module=r"lightning\.pytorch\.utilities\._pytree",
        why="Lightning's own pytree helper (`_tree_flatten`, used on batches and step outputs) "
        "builds torch's LeafSpec, which torch deprecates but still supports; it is Lightning's "
        "code to update, nothing a run of this project can change",
    ),
)

LOG_FILTERS: tuple[LogFilter, ...] = (
    LogFilter(
        logger="lightning.pytorch.utilities.rank_zero",
        message="💡 Tip: ",
        why="every Trainer advertises the litlogger and litmodels packages (cloud logging and model "
        "registry of lightning.ai) when they are absent; the project logs to CSV and wandb, and "
        "Lightning has no setting that turns the advertisement off",
    ),
)


class _Drop(logging.Filter):
    """Drops the records of one logger whose message starts with a pattern."""

    def __init__(self, pattern: str) -> None:
        super().__init__()
        self.pattern = re.compile(pattern)

    def filter(self, record: logging.LogRecord) -> bool:
        return self.pattern.match(record.getMessage()) is None


def is_own_warning(category: type[Warning], filename: str) -> bool:
    """True for a warning of the project: its category is defined in the package, or it was
    issued from (or, by its stacklevel, attributed to) a file of the package."""
    if category.__module__.split(".")[0] == PACKAGE:
        return True
    try:
        return Path(filename).resolve().is_relative_to(PACKAGE_DIR)
    except (OSError, ValueError):
        return False


class _Console:
    """What `setup_console` installed in this process: the program's name, the
    `warnings.showwarning` it replaced (still used for third-party warnings), the log filters."""

    prog = "epn"
    previous = staticmethod(warnings.showwarning)
    log_filters: set[tuple[str, str]] = set()


def show_warning(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    file: TextIO | None = None,
    line: str | None = None,
) -> None:
    """`warnings.showwarning` of the console scripts: the project's own warnings as
    `<prog>: warning: <message>`; any other as Python shows it (with its source, to find it)."""
    if not is_own_warning(category, filename):
        _Console.previous(message, category, filename, lineno, file, line)
        return
    stream = file if file is not None else sys.stderr
    try:
        print(f"{_Console.prog}: warning: {message}", file=stream, flush=True)
    except OSError:  # a closed stderr: nowhere to warn
        pass
    to_log_files(f"{category.__name__}: {message}")


def to_log_files(text: str) -> None:
    """`text` as a WARNING record of logger `py.warnings` into the root logger's log files only
    (Hydra's `<run dir>/<job>.log`), so the run keeps it without a second line on the console."""
    logger = logging.getLogger("py.warnings")
    record = logger.makeRecord(logger.name, logging.WARNING, __file__, 0, text, None, None)
    for handler in logging.getLogger().handlers:
        if isinstance(handler, logging.FileHandler) and record.levelno >= handler.level:
            handler.handle(record)


def install_filters() -> None:
    """Ignore every WARNING_FILTERS entry and drop every LOG_FILTERS record (idempotent)."""
    for entry in WARNING_FILTERS:
        warnings.filterwarnings("ignore", message=entry.message, category=entry.category, module=entry.module)
    for entry in LOG_FILTERS:
        if (entry.logger, entry.message) not in _Console.log_filters:
            logging.getLogger(entry.logger).addFilter(_Drop(entry.message))
            _Console.log_filters.add((entry.logger, entry.message))


def lightning_logs_once() -> None:
    """Remove the stderr handler that `import lightning` gives logger `lightning` when the root
    logger has handlers (Hydra's console and log file): Lightning's records reach those already,
    so each of its lines would print twice. Call it after importing Lightning."""
    logger = logging.getLogger("lightning")
    if not logging.getLogger().handlers or not logger.propagate:
        return
    for handler in list(logger.handlers):
        if type(handler) is logging.StreamHandler:
            logger.removeHandler(handler)


def setup_console(prog: str) -> None:
    """Install the third-party filters and the warning format of console script `prog` (and
    `lightning_logs_once` when Lightning is already imported)."""
    install_filters()
    if "lightning" in sys.modules:
        lightning_logs_once()
    _Console.prog = prog
    if warnings.showwarning is not show_warning:
        _Console.previous = warnings.showwarning
        warnings.showwarning = show_warning
