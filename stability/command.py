"""The command-line contract shared by every command.

``stabmap``, ``ringsim``, ``platoon-sweep``, ``platoon-crossval``, ``platoon-mixed`` and
``platoon-reproduce`` follow the design's contract:

* ``--help``, ``--version``; results on stdout or in the named file, progress on stderr only;
* bad input: one line ``PROG: error: ...`` on stderr naming the value and what was expected,
  exit status 2 (:data:`EXIT_USAGE`), never a traceback; options are checked before any work;
* Ctrl-C: one line ``PROG: interrupted`` on stderr, exit status 130 (:data:`EXIT_INTERRUPTED`);
  from then on further Ctrl-C are ignored while the process winds down, so that nothing prints
  ``Exception ignored ... KeyboardInterrupt`` or changes the exit status. An interruption that
  surfaces from compiled code as a ``SystemError`` caused by the ``KeyboardInterrupt`` counts as
  Ctrl-C (:func:`stability.sweeps.caused_by_interrupt`);
* a broken pipe (``stabmap ... | head``): the command stops quietly.

A Ctrl-C while Python is still importing the command's modules (its first second or so)
happens before any of this is in place and prints Python's own traceback.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import threading
from collections.abc import Callable, Sequence
from typing import Any, NoReturn

__all__ = ["EXIT_OK", "EXIT_FAILED", "EXIT_USAGE", "EXIT_UNCERTIFIED", "EXIT_INTERRUPTED",
           "CommandParser", "OneLineParser", "version", "finite_float", "float_or_inf", "error",
           "ignore_further_interrupts", "run_command"]

#: Exit statuses: success, a run that failed (e.g. a non-finite state), bad input, results
#: printed but not all certified (``stabmap``), Ctrl-C.
EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_UNCERTIFIED, EXIT_INTERRUPTED = 0, 1, 2, 3, 130


def version() -> str:
    """The installed version of ``platoon-stability`` (``0+unknown`` from a bare checkout).

    Examples
    --------
    >>> version().count(".") >= 1 or version() == "0+unknown"
    True
    """
    from importlib.metadata import PackageNotFoundError, version as _version

    try:
        return _version("platoon-stability")
    except PackageNotFoundError:
        return "0+unknown"


class CommandParser(argparse.ArgumentParser):
    """``argparse`` with the contract: one-line errors with exit status 2, and ``--version``.

    The usage stays in ``--help``; an error reads ``PROG: error: MESSAGE (see PROG --help)``.

    Examples
    --------
    >>> ap = CommandParser(prog="demo")
    >>> ap.format_usage().strip()
    'usage: demo [-h] [--version]'
    """

    def __init__(self, *args: Any, **kw: Any) -> None:
        super().__init__(*args, **kw)
        self.add_argument("--version", action="version", version=f"%(prog)s {version()}")

    def error(self, message: str) -> NoReturn:
        """Print ``PROG: error: MESSAGE`` on stderr and exit with status 2."""
        # a subcommand's errors start with the command's name too ("platoon-sweep: error: ...")
        self.exit(EXIT_USAGE, f"{self.prog.split()[0]}: error: {message} (see {self.prog} --help)\n")


#: The parser of every command (its old name).
OneLineParser = CommandParser


def finite_float(text: str) -> float:
    """An ``argparse`` type: a finite number (``nan`` and ``inf`` are refused).

    Examples
    --------
    >>> finite_float("1e-3")
    0.001
    >>> finite_float("nan")
    Traceback (most recent call last):
    ...
    argparse.ArgumentTypeError: expected a finite number, got 'nan'
    """
    val = _number(text)
    if not math.isfinite(val):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return val


def float_or_inf(text: str) -> float:
    """An ``argparse`` type: a number or ``inf`` (``nan`` is refused).

    Examples
    --------
    >>> float_or_inf("inf")
    inf
    """
    val = _number(text)
    if math.isnan(val):
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}")
    return val


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


def error(prog: str, message: str, status: int = EXIT_USAGE) -> int:
    """Print ``PROG: error: MESSAGE`` (its first line) on stderr; returns ``status``."""
    first = str(message).splitlines()[0] if str(message) else "error"
    print(f"{prog}: error: {first}", file=sys.stderr)
    return status


def ignore_further_interrupts() -> None:
    """Ignore Ctrl-C from now on (the process is already stopping; main thread only)."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_command(prog: str, body: Callable[[Sequence[str] | None], int],
                argv: Sequence[str] | None = None, *, interrupted: str = "interrupted") -> int:
    """Run a command's ``body(argv)`` under the contract; returns the exit status.

    ``ValueError`` (and ``NotImplementedError``) is bad input: one line, status 2.
    ``MemoryError``: one line naming it, status 2 (the work does not fit; see
    :mod:`simulate.limits`). ``OSError``: one line, status 2 (an output could not be written).
    ``KeyboardInterrupt``: one line ``PROG: interrupted``, status 130. A broken pipe (the reader
    of stdout went away): quiet, status 1. ``SystemExit`` (from ``argparse``) passes through.

    Examples
    --------
    >>> def body(argv):
    ...     raise ValueError("--T nan: expected a finite number")
    >>> run_command("demo", body, [])  # prints "demo: error: --T nan: ..." on stderr
    2
    """
    try:
        return body(argv)
    except KeyboardInterrupt:
        ignore_further_interrupts()
        print(f"{prog}: {interrupted}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (ValueError, NotImplementedError) as exc:
        return error(prog, str(exc) or type(exc).__name__)
    except BrokenPipeError:  # e.g. piped into head: stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_FAILED
    except MemoryError:
        return error(prog, "out of memory: the run does not fit in this machine's memory "
                           "(reduce its size; see --help)")
    except OSError as exc:
        return error(prog, f"cannot write output: {exc}")
    except Exception as exc:
        from stability.sweeps import caused_by_interrupt

        if caused_by_interrupt(exc):
            ignore_further_interrupts()
            print(f"{prog}: {interrupted}", file=sys.stderr)
            return EXIT_INTERRUPTED
        raise
