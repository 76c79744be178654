"""User-facing errors (bad files, config values, checkpoints, empty splits) and how the console
scripts report them: one block `<prog>: error: <where>: expected ..., found ...` and an optional
hint, no traceback, exit status 2. `HYDRA_FULL_ERROR=1` or `EPN_DEBUG=1` re-raises instead.
"""

import functools
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

from epn_lightning.atomic import WriteError
from epn_lightning.runs import in_multirun

USAGE_EXIT_STATUS = 2
"""Exit status of a console script refusing its input (as argparse uses for bad arguments)."""

DEBUG_VARIABLES: tuple[str, ...] = ("HYDRA_FULL_ERROR", "EPN_DEBUG")


class UserError(Exception):
    """Something the user gave is wrong. `where` names the file (with line and column where
    known), the config key or the checkpoint; `hint` is one optional line on what to do."""

    def __init__(
        self, where: str | Path, expected: str, found: str | None = None, hint: str | None = None
    ) -> None:
        self.where = str(where)
        self.expected = expected
        self.found = found
        self.hint = hint
        message = f"{self.where}: expected {expected}"
        if found is not None:
            message += f", found {found}"
        super().__init__(message)

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickled as its class, message and attributes, whatever the subclass's __init__ takes:
        a refused job's error crosses process boundaries (joblib, submitit) intact."""
        return (_restore_error, (type(self), self.args, self.__dict__))


def _restore_error(cls: type[UserError], args: tuple[Any, ...], attributes: dict[str, Any]) -> UserError:
    """The inverse of UserError.__reduce__: the instance, without calling its __init__."""
    error = cls.__new__(cls)
    error.args = args
    error.__dict__.update(attributes)
    return error


class ConfigValueError(UserError, ValueError):
    """A config value that cannot work; `where` is the dotted key, e.g. `data.preprocess.kinematics`."""

    def __init__(self, key: str, expected: str, found: object, hint: str | None = None) -> None:
        super().__init__(f"config {key}", expected, found=repr(found), hint=hint)
        self.key = key


def choice_text(allowed: tuple[str, ...] | list[str]) -> str:
    """`'a' or 'b'`, or `one of 'a', 'b', 'c'`: what an error says a choice expects."""
    quoted = [repr(a) for a in allowed]
    return " or ".join(quoted) if len(quoted) == 2 else "one of " + ", ".join(quoted)


class InputFileError(UserError, OSError):
    """A file that is missing or cannot be read."""


class OutputFileError(UserError, OSError):
    """A file that cannot be written (an unwritable or read-only directory, a full disk)."""


class EmptySplitError(UserError, ValueError):
    """A split without samples where the command needs some."""


def debug_requested() -> bool:
    """True when HYDRA_FULL_ERROR or EPN_DEBUG is set to a non-empty value other than 0."""
    return any(os.environ.get(name, "") not in ("", "0") for name in DEBUG_VARIABLES)


def as_user_error(error: BaseException) -> UserError | None:
    """`error` as a UserError: itself, a required config value left unset, or an OSError naming
    a file (missing, unreadable, or one that cannot be written); else None."""
    if isinstance(error, UserError):
        return error
    missing = getattr(sys.modules.get("omegaconf.errors"), "MissingMandatoryValue", None)
    if missing is not None and isinstance(error, missing):  # a `???` key left unset (no import here)
        key = str(error.full_key or "?")
        return UserError(f"config {key}", f"a value (this command needs {key}=...)", found="none")
    if isinstance(error, WriteError):
        reason = (error.strerror or type(error).__name__).lower()
        return OutputFileError(error.filename, "a location this process can write", found=reason)
    if isinstance(error, OSError) and error.filename is not None:
        reason = error.strerror or type(error).__name__
        return InputFileError(error.filename, "a readable file", found=reason.lower())
    return None


def format_error(prog: str, error: UserError) -> str:
    """The block printed to stderr: `<prog>: error: <message>` and `<prog>: hint: <hint>`."""
    text = f"{prog}: error: {error}"
    if error.hint:
        text += f"\n{prog}: hint: {error.hint}"
    return text


F = TypeVar("F", bound=Callable[..., Any])


def reports_user_errors(prog: str) -> Callable[[F], F]:
    """Decorate a console script's body (a Hydra task function or an argparse main): a UserError
    is printed as `format_error` and the process exits with USAGE_EXIT_STATUS; any other error
    keeps its traceback. Under HYDRA_FULL_ERROR=1 / EPN_DEBUG=1 user errors are re-raised too.

    Applied beneath `@hydra.main`, so Hydra never wraps the error in its own report. In a
    Hydra multirun the block is printed and the error re-raised, so the job counts as failed; a
    single run's directory that Hydra chose is set aside under `refused/` (refused.py).
    """

    def decorate(function: F) -> F:
        @functools.wraps(function)
        def run(*args: Any, **kwargs: Any) -> Any:
            try:
                return function(*args, **kwargs)
            except Exception as error:
                user_error = as_user_error(error)
                if user_error is None or debug_requested():
                    raise
                message = format_error(prog, user_error)
                print(message, file=sys.stderr, flush=True)
                if in_multirun():
                    raise  # Hydra records the failed job and the sweep goes on with the others
                from epn_lightning.refused import set_aside_refused_run

                set_aside_refused_run(args[0] if args else None, message)  # no dated run dir stays
                raise SystemExit(USAGE_EXIT_STATUS) from None

        return run  # type: ignore[return-value]

    return decorate
