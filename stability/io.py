"""Output files written whole, at exactly the path given, or not at all.

Every file the toolkit writes (a simulation's ``.npz`` file, a sweep's NetCDF result, its chunk
store, figures, summaries) goes through :func:`atomic_output`: the writer fills a temporary file
in the target's own folder, which then replaces the target in one ``os.replace``. A writer that
fails (an exception, Ctrl-C, a full disk) leaves the target as it was, absent or with its
previous content, and no temporary file behind. :func:`check_output_path` refuses, before any
work is done, every path that could not be written as asked: an empty path, a folder, a missing
folder, anything but a regular file (a device such as ``/dev/null``, a FIFO, a symbolic link to
one), or a name without one of the expected suffixes. Nothing is ever appended to the name (as
``numpy.savez`` appends ``.npz``): the file is written at exactly the path given, or refused.

Only a process killed outright (``SIGKILL``, a power cut) can leave a temporary file, named
``<target name>.<random>.tmp`` beside the target; the sweep store removes such leftovers when it
is opened again.

Examples
--------
>>> import os, tempfile
>>> folder = tempfile.mkdtemp()
>>> target = os.path.join(folder, "table.txt")
>>> with atomic_output(target, suffix_check=(".txt",)) as tmp:
...     _ = tmp.write_text("a finished table\\n")
>>> open(target).read(), sorted(os.listdir(folder))
('a finished table\\n', ['table.txt'])
>>> check_output_path(os.path.join(folder, "table.csv"), (".txt",))  # doctest: +ELLIPSIS
Traceback (most recent call last):
...
ValueError: output '...table.csv': expected a file name ending in .txt
"""

from __future__ import annotations

import contextlib
import os
import stat
import tempfile
import threading
from collections.abc import Iterator, Sequence
from pathlib import Path

__all__ = ["check_output_path", "atomic_output", "atomic_outputs", "atomic_write"]

_UMASK_LOCK = threading.Lock()


def _kind(mode: int) -> str:
    """What a non-regular file is, for messages."""
    for test, name in ((stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISSOCK, "a socket"),
                       (stat.S_ISDIR, "a folder")):
        if test(mode):
            return name
    return "not a regular file"


def check_output_path(path: str | os.PathLike, allowed_suffixes: Sequence[str] | None = None) -> Path:
    """The output path, if a file can be written there as asked; ``ValueError`` otherwise.

    Parameters
    ----------
    path : str or path-like
        Where the file is to be written.
    allowed_suffixes : sequence of str, optional
        Accepted endings of the file name (``(".npz",)``; compared without regard to case).
        ``None`` accepts any name.

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        One line naming the path and what was expected, for: an empty path, an existing folder,
        a folder that does not exist (or is not a folder, or cannot be written), an existing path
        that is not a regular file (a device, a FIFO, a socket, a symbolic link to one of these,
        or a broken symbolic link), a name without one of ``allowed_suffixes``.

    Examples
    --------
    >>> check_output_path("/dev/null", (".npz",))
    Traceback (most recent call last):
    ...
    ValueError: output '/dev/null' is a character device: expected a regular file (a name like out.npz)
    >>> check_output_path("", None)
    Traceback (most recent call last):
    ...
    ValueError: output path is empty: expected a file name
    """
    text = "" if path is None else os.fspath(path)
    if isinstance(text, bytes):
        text = os.fsdecode(text)
    example = f"a name like out{allowed_suffixes[0]}" if allowed_suffixes else "a file name"
    if not text.strip():
        raise ValueError("output path is empty: expected a file name")
    p = Path(text)
    if p.is_dir():
        raise ValueError(f"output {text!r} is a folder: expected {example}")
    parent = p.parent
    if not parent.exists():
        raise ValueError(f"output {text!r}: folder {str(parent)!r} does not exist")
    if not parent.is_dir():
        raise ValueError(f"output {text!r}: {str(parent)!r} is not a folder")
    try:
        mode = os.stat(p).st_mode  # follows symbolic links: what a write would reach
    except FileNotFoundError:
        if os.path.lexists(p):
            raise ValueError(f"output {text!r} is a broken symbolic link: expected a regular file") from None
        mode = None
    except OSError as exc:
        raise ValueError(f"output {text!r} cannot be examined: {exc.strerror or exc}") from None
    if mode is not None and not stat.S_ISREG(mode):
        raise ValueError(f"output {text!r} is {_kind(mode)}: expected a regular file ({example})")
    if allowed_suffixes is not None:
        name = p.name.lower()
        if not any(name.endswith(s.lower()) and len(name) > len(s) for s in allowed_suffixes):
            raise ValueError(f"output {text!r}: expected a file name ending in "
                             f"{' or '.join(allowed_suffixes)}")
    target_folder = Path(os.path.realpath(p)).parent
    if not os.access(target_folder, os.W_OK | os.X_OK):
        raise ValueError(f"output {text!r}: folder {str(target_folder)!r} is not writable")
    return p


def _umask() -> int:
    """The process's umask, without changing it where the system can tell (Linux)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    with _UMASK_LOCK:  # elsewhere: set and restore (a short window for other threads)
        mask = os.umask(0o022)
        os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, *,
                  suffix_check: Sequence[str] | None = None) -> Iterator[Path]:
    """Write a file atomically: yield a temporary path beside the target, then rename it.

    The path is checked first (:func:`check_output_path` with ``suffix_check`` as the allowed
    suffixes). The temporary file is created empty in the target's folder
    (``tempfile.mkstemp``), with the permissions a new file gets (``0o666 & ~umask``). When the
    block ends normally the file is flushed to disk and replaces the target (``os.replace``); a
    symbolic link to a regular file is written through (the link stays, its target is replaced).
    On any exception, ``KeyboardInterrupt`` included, the temporary file is removed, the target
    is left untouched, and the exception propagates.

    Parameters
    ----------
    path : str or path-like
        The file to write.
    suffix_check : sequence of str, optional
        Accepted endings of the file name; ``None`` accepts any.

    Yields
    ------
    Path
        The temporary file to write (open it by name; writers that pick their own file name,
        like ``numpy.savez`` given a name without ``.npz``, must be given an open file instead).

    Raises
    ------
    ValueError
        The path cannot be written as asked (before anything is created).
    OSError
        Writing or renaming failed (the temporary file is removed).

    Examples
    --------
    >>> import numpy as np, os, tempfile
    >>> target = os.path.join(tempfile.mkdtemp(), "x.npz")
    >>> with atomic_output(target, suffix_check=(".npz",)) as tmp, open(tmp, "wb") as fh:
    ...     np.savez(fh, x=np.arange(3))
    >>> np.load(target)["x"].tolist()
    [0, 1, 2]
    """
    target = check_output_path(path, suffix_check)
    if target.is_symlink():
        target = Path(os.path.realpath(target))
    # the target's name (shortened: the temporary name must fit the file system's limit)
    fd, name = tempfile.mkstemp(dir=target.parent, prefix=f"{target.name[:120]}.", suffix=".tmp")
    tmp = Path(name)
    try:
        try:
            os.fchmod(fd, 0o666 & ~_umask())
        finally:
            os.close(fd)
        yield tmp
        with open(tmp, "rb+") as fh:  # on disk before the rename: a crash leaves old or new
            os.fsync(fh.fileno())
        os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


@contextlib.contextmanager
def atomic_outputs(paths: Sequence[str | os.PathLike], *,
                   suffix_checks: Sequence[Sequence[str] | None] | None = None) -> Iterator[list[Path]]:
    """Write several files all or nothing: one temporary path per target, renamed together.

    Every path is checked before anything is created. The targets are replaced only after the
    whole block has succeeded (in order); if it fails, every temporary file is removed and no
    target changes. (Only a failure between two of the final renames, e.g. the disk vanishing,
    could leave some targets replaced and others not.)

    Parameters
    ----------
    paths : sequence of path
        The files to write (distinct).
    suffix_checks : sequence, optional
        Accepted suffixes per path (see :func:`atomic_output`).

    Yields
    ------
    list of Path
        The temporary files, in the order of ``paths``.

    Examples
    --------
    >>> import os, tempfile
    >>> d = tempfile.mkdtemp()
    >>> try:
    ...     with atomic_outputs([os.path.join(d, "a.txt"), os.path.join(d, "b.txt")]) as (a, b):
    ...         _ = a.write_text("first")
    ...         raise RuntimeError("the second writer failed")
    ... except RuntimeError:
    ...     pass
    >>> os.listdir(d)
    []
    """
    checks = list(suffix_checks) if suffix_checks is not None else [None] * len(paths)
    if len(checks) != len(paths):
        raise ValueError("give one suffix check per path")
    resolved = [check_output_path(p, c) for p, c in zip(paths, checks)]
    if len({os.path.realpath(p) for p in resolved}) != len(resolved):
        raise ValueError(f"outputs {', '.join(repr(str(p)) for p in resolved)}: the same file twice")
    with contextlib.ExitStack() as stack:
        # exits run last-in first-out: enter in reverse so the renames happen in order
        tmps = [stack.enter_context(atomic_output(p, suffix_check=c))
                for p, c in reversed(list(zip(resolved, checks)))]
        yield tmps[::-1]


def atomic_write(path: str | os.PathLike, data: bytes | str, *,
                 suffix_check: Sequence[str] | None = None) -> Path:
    """Write ``data`` (bytes, or text as UTF-8) to ``path`` through :func:`atomic_output`.

    Returns
    -------
    Path
        The path written.

    Examples
    --------
    >>> import os, tempfile
    >>> p = atomic_write(os.path.join(tempfile.mkdtemp(), "s.json"), '{"a": 1}')
    >>> p.read_text()
    '{"a": 1}'
    """
    with atomic_output(path, suffix_check=suffix_check) as tmp:
        tmp.write_bytes(data.encode() if isinstance(data, str) else data)
    return Path(path)
