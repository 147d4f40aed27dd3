"""How the ``gridswarm`` command ends: a result, or one line on stderr — never a traceback unless asked.

A `GridswarmError` says its own message and exit code (2: the command or its inputs are wrong, a `UsageError`;
1: the work failed). Click's own usage errors (an unknown flag, a value not among the choices, a missing file)
are usage errors too; an `OSError` that reaches the top names its file and the system's reason and exits 1; a
module of an extra the installation lacks (`gridswarm.extras`) names the extra and its install command, exit 1.
``gridswarm --debug …`` shows the traceback of any of them instead. Anything else is a bug and keeps its
traceback.
"""

from __future__ import annotations

import sys
import traceback
from collections.abc import Callable

import typer

from gridswarm.errors import GridswarmError
from gridswarm.extras import missing_extra

USAGE = 2
FAILED = 1
INTERRUPTED = 130


def one_line(exc: BaseException) -> tuple[str, int] | None:
    """(message, exit code) of an error a user can act on; None for a bug."""
    if isinstance(exc, GridswarmError):
        return str(exc), exc.exit_code
    if isinstance(exc, typer.TyperException):  # click's errors, as typer ships them: usage errors say 2
        ctx = getattr(exc, "ctx", None)
        text = exc.format_message().replace("Value error, ", "").rstrip(".")  # type: ignore[attr-defined]
        code = getattr(exc, "exit_code", FAILED)
        return (f"{text} (see {ctx.command_path} --help)" if ctx is not None and code == USAGE else text), code
    if isinstance(exc, OSError) and exc.filename is not None:
        return f"{exc.filename}: {exc.strerror or exc}", FAILED
    if isinstance(exc, ModuleNotFoundError) and (hint := missing_extra(exc)) is not None:
        return hint, FAILED  # an optional dependency; any other missing module is a bug
    return None


def run(command: Callable[..., object], debug: Callable[[], bool]) -> int:
    """Run a click/typer command without its own error printing; returns the exit code. ``debug()`` is read after
    the failure, so a ``--debug`` anywhere among the root options counts."""
    try:
        code = command(standalone_mode=False, prog_name="gridswarm")  # also as python -m gridswarm
    except typer.Abort:
        return INTERRUPTED
    except (GridswarmError, typer.TyperException, OSError, ModuleNotFoundError) as exc:
        if isinstance(exc, typer.TyperException) and exc.format_message().startswith("Usage:"):  # type: ignore[attr-defined]
            print(exc.format_message(), file=sys.stderr)  # type: ignore[attr-defined]  # a bare group: its help
            return USAGE
        said = one_line(exc)
        if said is None:
            raise
        if debug():
            traceback.print_exception(exc, file=sys.stderr)
        message, code = said
        print(f"error: {message}", file=sys.stderr)
        return code
    return code if isinstance(code, int) else 0
