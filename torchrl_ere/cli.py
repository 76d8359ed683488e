"""What every command shares: a user error is one line on stderr and exit status 2, never a traceback.

A user error is something the person running the command can fix: a bad argument or config value, a
missing or empty zoo folder, a missing, corrupt or unsafe checkpoint, a folder that cannot be written.
Commands check these before they build any env (:func:`user_errors` around the checks) and let
programming errors raise as usual.

Examples:
    >>> one_line(ValueError("first\\n   second"))
    'first second'
    >>> with user_errors("demo"):  # doctest: +SKIP
    ...     raise FileNotFoundError("no checkpoint at x.pt")   # prints "demo: error: no checkpoint at x.pt", exits 2
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
from pathlib import Path
from typing import Iterator, NoReturn

#: Exit status of a user error (argparse's, Hydra's and the shell's convention for bad usage).
EXIT_USAGE = 2
#: Exceptions that mean "fix your input"; CheckpointError and ZooFileError are ValueErrors.
USER_ERRORS = (ValueError, FileNotFoundError, NotADirectoryError, IsADirectoryError, PermissionError)


def one_line(err: BaseException | str) -> str:
    """The message of ``err`` on one line (messages built from several parts may wrap)."""
    return " ".join(str(err).split())


def fail(prog: str, message: BaseException | str) -> NoReturn:
    """Print ``<prog>: error: <message>`` on stderr and exit with :data:`EXIT_USAGE`."""
    print(f"{prog}: error: {one_line(message)}", file=sys.stderr, flush=True)
    raise SystemExit(EXIT_USAGE)


@contextlib.contextmanager
def user_errors(prog: str, extra: tuple[type[BaseException], ...] = ()) -> Iterator[None]:
    """Turn a :data:`USER_ERRORS` (or ``extra``) exception raised in the block into :func:`fail`."""
    try:
        yield
    except USER_ERRORS + extra as err:
        cause = err.__cause__
        fail(prog, f"{err} ({cause})" if cause is not None and str(cause) not in str(err) else err)


def check_writable(path: str | os.PathLike, what: str) -> None:
    """``path`` (a folder, or a file when ``what`` names one) can be created and written; creates nothing.

    Probes the nearest existing ancestor with a temporary file (permission bits alone do not say it
    for root, read-only mounts or ``/proc``).
    """
    target = Path(path).expanduser().absolute()
    existing = target
    while not existing.exists():
        existing = existing.parent
    folder = existing if existing != target or target.is_dir() else target.parent
    if existing.exists() and not existing.is_dir() and existing != target:
        raise NotADirectoryError(f"cannot write the {what} {str(target)!r}: {str(existing)!r} is not a folder")
    if existing == target and target.is_dir() and what.endswith("file"):
        raise IsADirectoryError(f"cannot write the {what} {str(target)!r}: it is a folder")
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as err:
        raise PermissionError(f"cannot write the {what} {str(target)!r}: {str(folder)!r} is not writable "
                              f"({err.strerror or err})") from None
