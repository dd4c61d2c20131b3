"""The command-line contract shared by the simulator's commands.

``ringsim``, ``platoon-sweep``, ``platoon-crossval``, ``platoon-mixed`` and ``platoon-reproduce``
follow the design's contract:

* bad input: one line ``PROG: error: ...`` on stderr naming the value and what was expected,
  exit status 2 (:data:`EXIT_USAGE`), never a traceback; options are checked before any work;
* Ctrl-C: one line ``PROG: interrupted`` on stderr, exit status 130 (:data:`EXIT_INTERRUPTED`);
  from then on further Ctrl-C are ignored while the process winds down, so that nothing prints
  ``Exception ignored ... KeyboardInterrupt`` or changes the exit status. An interruption that
  surfaces from compiled code as a ``SystemError`` caused by the ``KeyboardInterrupt`` counts as
  Ctrl-C (:func:`stability.sweep_executors.caused_by_interrupt`).

A Ctrl-C while Python is still importing the command's modules (its first second or so)
happens before any of this is in place and prints Python's own traceback.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
from typing import Callable, NoReturn, Sequence

from stability.sweep_executors import caused_by_interrupt

__all__ = ["EXIT_OK", "EXIT_FAILED", "EXIT_USAGE", "EXIT_INTERRUPTED", "OneLineParser",
           "finite_float", "float_or_inf", "error", "ignore_further_interrupts", "run_command"]

#: Exit statuses: success, a run that failed (e.g. a non-finite state), bad input, Ctrl-C.
EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


class OneLineParser(argparse.ArgumentParser):
    """``argparse`` whose errors are one line and exit status 2 (the usage stays in ``--help``)."""

    def error(self, message: str) -> NoReturn:
        """Print ``PROG: error: MESSAGE`` on stderr and exit with status 2."""
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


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
    ``KeyboardInterrupt``: one line ``PROG: interrupted``, status 130. ``SystemExit`` (from
    ``argparse``) passes through.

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
    except MemoryError:
        return error(prog, "out of memory: the run does not fit in this machine's memory "
                           "(reduce its size; see --help)")
    except OSError as exc:
        return error(prog, f"cannot write output: {exc}")
    except Exception as exc:
        if caused_by_interrupt(exc):
            ignore_further_interrupts()
            print(f"{prog}: {interrupted}", file=sys.stderr)
            return EXIT_INTERRUPTED
        raise
