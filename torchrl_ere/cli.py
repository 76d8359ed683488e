"""What every command shares: a user error is one line on stderr and exit status 2, never a traceback.

A user error is something the person running the command can fix: a bad argument or config value, a
missing or empty zoo folder, a missing, corrupt or unsafe checkpoint, a folder that cannot be written.
Commands check these before they build any env (:func:`user_errors` around the checks) and let
programming errors raise as usual. An output that fails while the command runs (a full disk, a quota)
is one too: :class:`OutputError`, raised by :func:`write_atomically` and the run's own writes.

Examples:
    >>> one_line(ValueError("first\\n   second"))
    'first second'
    >>> did_you_mean("episode", ["episodes", "games"])
    " (did you mean 'episodes'?)"
    >>> with user_errors("demo"):  # doctest: +SKIP
    ...     raise FileNotFoundError("no checkpoint at x.pt")   # prints "demo: error: no checkpoint at x.pt", exits 2
"""

from __future__ import annotations

import contextlib
import dataclasses
import difflib
import importlib.util
import os
import re
import sys
import tempfile
from pathlib import Path
from typing import Iterator, NoReturn

#: Exit status of a user error (argparse's, Hydra's and the shell's convention for bad usage).
EXIT_USAGE = 2


class OutputError(OSError):
    """A file the command writes cannot be written: an unwritable folder, a full disk, a quota."""


#: Exceptions that mean "fix your input"; CheckpointError and ZooFileError are ValueErrors.
USER_ERRORS = (ValueError, FileNotFoundError, NotADirectoryError, IsADirectoryError, PermissionError, OutputError)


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
        fail(prog, describe(err))


def describe(err: BaseException) -> str:
    """``err``'s message on one line, with its cause when the message does not already say it (and without
    the search path Hydra lists after a missing config: every user gets the same packaged one)."""
    cause = err.__cause__
    message = f"{err} ({cause})" if cause is not None and str(cause) not in str(err) else str(err)
    return one_line(message.partition("Config search path:")[0])


def did_you_mean(key: str, valid) -> str:
    """`` (did you mean '<k>'?)`` for the one of ``valid`` closest to a mistyped ``key``, else ``""``."""
    close = difflib.get_close_matches(key, list(valid), n=1)
    return f" (did you mean {close[0]!r}?)" if close else ""


def require_extra(extra: str, *modules: str, needed_by: str) -> None:
    """A ValueError naming the pip extra ``extra`` unless every one of ``modules`` is installed; imports nothing
    (checked before any work, so a missing package does not end a run after its work is done)."""
    for module in modules:
        try:
            found = importlib.util.find_spec(module) is not None
        except (ImportError, ValueError):  # its parent package is missing too
            found = False
        if not found:
            raise ValueError(f'{needed_by} needs the {extra} extra ({module} is not installed): '
                             f'pip install "torchrl_ere[{extra}]"')


def plain_text(doc: str) -> str:
    """A docstring as ``--help`` text: reST's ``code`` as `code`, its roles (:func:`x`) as x, ``::`` as ``:``."""
    text = re.sub(r":\w+:`~?([^`]+)`", r"\1", doc.strip()).replace("``", "`")
    return re.sub(r"::$", ":", text, flags=re.MULTILINE)


def usage(doc: str, config: type) -> str:
    """``--help`` of a key=value command: its module docstring (:func:`plain_text`) and every field of its
    ``config`` dataclass with the default."""
    keys = "\n".join(f"  {f.name}={'<required>' if f.default == '???' else f.default}"
                     for f in dataclasses.fields(config))
    return f"{plain_text(doc)}\n\nKeys (key=value, defaults shown):\n{keys}"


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
        raise OutputError(f"cannot write the {what} {str(target)!r}: {str(folder)!r} is not writable "
                          f"({err.strerror or err})") from None


def output_error(err: OSError, path: str | os.PathLike) -> OutputError:
    """``err`` (raised writing ``path``) as one line: ``no space left on device writing <path>``."""
    cause = err.strerror or str(err)
    return OutputError(f"{cause[:1].lower()}{cause[1:]} writing {path}")


def write_atomically(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``<path>.tmp``, fsync it and move it onto ``path``: ``path`` is the old file or the new
    one, never a torn one. On any failure (or an exception raised by a signal) the temporary file is
    removed; an ``OSError`` becomes an :class:`OutputError` naming the path and the cause."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as err:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
        if isinstance(err, OSError) and not isinstance(err, OutputError):
            raise output_error(err, path) from None
        raise


def append(path: str | os.PathLike, data: bytes) -> None:
    """Append ``data`` to ``path``; on an ``OSError`` the file is cut back to its old size (no torn line left)
    and an :class:`OutputError` names the path and the cause."""
    path = Path(path)
    size = path.stat().st_size if path.exists() else 0
    try:
        with open(path, "ab") as f:
            f.write(data)
    except OSError as err:
        with contextlib.suppress(OSError):
            os.truncate(path, size)
        raise output_error(err, path) from None


#: Per Hydra command (``train``, ``retrain``): the config groups it composes, in the order its ``--help``
#: lists them; a tuple names the only options of that group the command accepts (None: all of them).
COMMAND_GROUPS: dict[str, dict[str, tuple[str, ...] | None]] = {}


def group_options(group: str) -> list[str]:
    """The options of a config group: from Hydra's search path while Hydra runs (``--config-dir`` options
    included), else from the packaged configs."""
    from hydra.core.global_hydra import GlobalHydra

    if GlobalHydra.instance().is_initialized():
        return sorted(GlobalHydra.instance().config_loader().get_group_options(group))
    from torchrl_ere import CONFIG_DIR

    return sorted(p.stem for p in (CONFIG_DIR / group).glob("*.yaml"))


def help_groups(command: str) -> str:
    """``group: option, option`` lines of the groups ``command`` uses (the ``${help_groups:<command>}``
    resolver of its ``--help`` template; Hydra's own list would name every group in the config folder)."""
    if command not in COMMAND_GROUPS:
        raise ValueError(f"no config groups registered for command {command!r}; known: {', '.join(COMMAND_GROUPS)}")
    lines = []
    for group, accepted in COMMAND_GROUPS[command].items():
        options = [o for o in group_options(group) if accepted is None or o in accepted]
        lines.append(f"{group}: {', '.join(options)}")
    return "\n".join(lines)


def register_help_resolver() -> None:
    """Register ``${help_groups:<command>}`` (idempotent)."""
    from omegaconf import OmegaConf

    if not OmegaConf.has_resolver("help_groups"):
        OmegaConf.register_new_resolver("help_groups", help_groups)
