"""What every command shares: a user error is one line on stderr and exit status 2, never a traceback.

A user error is something the person running the command can fix: a bad argument or config value, a
missing or empty zoo folder, a missing, corrupt or unsafe checkpoint, a folder that cannot be written.
Commands check these before they build any env (:func:`user_errors` around the checks) and let
programming errors raise as usual.

The Hydra commands (``train``, ``retrain``) share their entry here (:func:`command`): composing a
config as Hydra would, checking the keys, every job of a multirun and the run folder before Hydra
makes any folder, and ``resume=true`` (:func:`resume`).

Examples:
    >>> one_line(ValueError("first\\n   second"))
    'first second'
    >>> with user_errors("demo"):  # doctest: +SKIP
    ...     raise FileNotFoundError("no checkpoint at x.pt")   # prints "demo: error: no checkpoint at x.pt", exits 2
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import os
import re
import sys
import tempfile
from pathlib import Path
from typing import Iterator, NoReturn

from hydra.errors import HydraException
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from torchrl_ere import CONFIG_DIR

#: Exit status of a user error (argparse's, Hydra's and the shell's convention for bad usage).
EXIT_USAGE = 2
#: Exceptions that mean "fix your input"; CheckpointError and ZooFileError are ValueErrors.
USER_ERRORS = (ValueError, FileNotFoundError, NotADirectoryError, IsADirectoryError, PermissionError)
#: Composition errors (unknown key or option, a value of the wrong type) are user errors too.
CONFIG_ERRORS = (HydraException, OmegaConfBaseException)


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
    """``err``'s message on one line, with its cause when the message does not already say it."""
    cause = err.__cause__
    return one_line(f"{err} ({cause})" if cause is not None and str(cause) not in str(err) else err)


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


#: Per Hydra command (``train``, ``retrain``): the config groups it composes, in the order its ``--help``
#: lists them; a tuple names the only options of that group the command accepts (None: all of them).
COMMAND_GROUPS: dict[str, dict[str, tuple[str, ...] | None]] = {}


def group_options(group: str) -> list[str]:
    """The options of a config group: from Hydra's search path while Hydra runs (``--config-dir`` options
    included), else from the packaged configs."""
    from hydra.core.global_hydra import GlobalHydra

    if GlobalHydra.instance().is_initialized():
        return sorted(GlobalHydra.instance().config_loader().get_group_options(group))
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
    if not OmegaConf.has_resolver("help_groups"):
        OmegaConf.register_new_resolver("help_groups", help_groups)


def compose(overrides: list[str], config_name: str = "config", config_dir: str | None = None) -> DictConfig:
    """The config Hydra would compose for ``overrides`` (``hydra.*`` left out but ``hydra.searchpath``), with
    the run folder; ``config_dir``: a ``--config-dir`` searched after the packaged configs, as Hydra does."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    register_help_resolver()  # the config's hydra.help.template uses it
    kept = [o for o in overrides if not o.startswith("hydra.") or o.startswith("hydra.searchpath=")]
    if config_dir is not None:
        kept.append(search_path_override(config_dir))
    with initialize_config_dir(config_dir=str(CONFIG_DIR), version_base="1.3"):
        return hydra_compose(config_name, overrides=kept, return_hydra_config=True)


def search_path_override(config_dir: str) -> str:
    """``hydra.searchpath=[...]`` adding ``config_dir`` (what ``--config-dir`` does) to a composition."""
    path = Path(config_dir).expanduser().absolute()
    if not path.is_dir():
        raise NotADirectoryError(f"--config-dir {config_dir}: no such folder")
    return f"hydra.searchpath=['file://{path}']"


def run_dir_of(overrides: list[str], cfg: DictConfig, job: str = "train") -> Path:
    """``hydra.run.dir``: as given on the command line, else the config's pattern resolved now."""
    given = [o.partition("=")[2] for o in overrides if o.startswith("hydra.run.dir=")]
    if given:
        return Path(given[-1])
    from hydra.core.utils import JobRuntime

    JobRuntime.instance().set("name", job)  # ${now:...} and ${hydra:...} resolve outside a launch too
    return Path(OmegaConf.select(cfg, "hydra.run.dir"))


def resume(overrides: list[str], argv: list[str], *, prog: str, config_name: str, to_config, run) -> int:
    """Continue the run in ``hydra.run.dir`` under its own config (see :mod:`torchrl_ere.training.resume`);
    ``run(cfg, run_dir)`` is the command's loop."""
    from torchrl_ere.training.resume import record_resume, requested_values, resume_config

    run_dir = [o.partition("=")[2] for o in overrides if o.startswith("hydra.run.dir=")]
    if not run_dir:
        fail(prog, f"resume=true needs the run folder: python -m {prog} resume=true hydra.run.dir=<run dir>")
    run_dir = Path(run_dir[-1])
    with user_errors(prog, CONFIG_ERRORS):
        if not run_dir.is_dir():
            raise FileNotFoundError(f"no run folder {str(run_dir)!r} to resume")
        check_writable(run_dir, "run folder")
        composed = OmegaConf.to_container(compose(overrides, config_name), resolve=False)
        composed.pop("hydra", None)
        requested = requested_values(OmegaConf.to_container(OmegaConf.create(composed), resolve=True), overrides)
        cfg, changes, state = resume_config(run_dir, requested, resume_from=requested.get("resume_from"),
                                            to_config=to_config)
        record_resume(run_dir, state, changes, argv)
    if changes:
        print(f"[torchrl_ere] resume changes {', '.join(f'{k}: {a!r} -> {b!r}' for k, (a, b) in changes.items())}")
    run(cfg, run_dir)
    return 0


def hydra_args(argv: list[str]):
    """``argv`` as Hydra's own parser reads it, or None where it rejects them (Hydra then says why)."""
    from hydra._internal.utils import get_args_parser

    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        try:
            return get_args_parser().parse_args(argv)
        except SystemExit:
            return None


def check_keys(overrides: list[str], *, job: str, schema: type, hints: dict[str, str] | None = None) -> None:
    """Each plain override (no ``+``/``~``, no ``hydra``) sets a key of ``schema`` or picks one of the command's
    groups: otherwise a ValueError naming what the command takes (Hydra would answer "append with +key=...",
    which the schema rejects in turn)."""
    groups = list(COMMAND_GROUPS[job])
    keys = [f.name for f in dataclasses.fields(schema) if f.name not in groups]
    for override in overrides:
        if override.startswith(("+", "~")) or override.startswith(("hydra.", "hydra/", "hydra=")):
            continue
        top = re.split(r"[./@]", override.partition("=")[0], maxsplit=1)[0]
        if top in groups or top in keys:
            continue
        hint = (hints or {}).get(top, "")
        raise ValueError(f"{job} has no {top!r} (in {override!r}){': ' + hint if hint else ''}; it takes the groups "
                         f"{', '.join(groups)} and the keys {', '.join(keys)} (python -m torchrl_ere.{job} --help)")


def sweep_errors(overrides: list[str], *, config_name: str, to_config, config_dir: str | None, job: str) -> list[str]:
    """Every job of the multirun ``-m <overrides>`` composed and validated before any starts: one line per bad
    job (its number, its overrides and what is wrong), and one if the sweep folder cannot be written.
    Empty: all good (or a sweeper other than Hydra's basic one, whose jobs are not known in advance)."""
    from torchrl_ere.training.sweeps import expand_sweep

    extra = [search_path_override(config_dir)] if config_dir is not None else []
    expanded = expand_sweep(overrides + extra, config_name=config_name)
    if expanded is None:
        return []
    sweep_cfg, jobs = expanded
    if len(jobs) > 20:
        print(f"[torchrl_ere] checking the {len(jobs)} jobs of the sweep before launching any", flush=True)
    errors = []
    for num, overrides_of_job in enumerate(jobs):
        try:
            composed = compose(overrides_of_job, config_name, config_dir)
            to_config(OmegaConf.masked_copy(composed, [k for k in composed if k != "hydra"]))
        except USER_ERRORS + CONFIG_ERRORS as err:
            errors.append(f"job {num} ({' '.join(overrides_of_job) or 'no overrides'}): {describe(err)}")
    from hydra.core.utils import JobRuntime

    JobRuntime.instance().set("name", job)
    try:
        check_writable(OmegaConf.select(sweep_cfg, "hydra.sweep.dir"), "sweep folder")
    except USER_ERRORS as err:
        errors.append(describe(err))
    return errors


def command(argv: list[str] | None, *, prog: str, config_name: str, to_config, job: str, launch, run, schema: type,
            hints: dict[str, str] | None = None) -> int:
    """A Hydra command's entry: ``resume=true`` continues a run (:func:`resume`, ``run(cfg, run_dir)`` is the
    command's loop); otherwise the run (or every job of a ``-m`` multirun) is validated before Hydra makes any
    folder, then ``launch()`` (the Hydra main) runs. ``schema``: the root config class (its fields and the
    command's groups are the keys it takes)."""
    register_help_resolver()  # the --help template's ${help_groups:<job>}
    argv = list(sys.argv[1:] if argv is None else argv)
    flags = [a for a in argv if a.startswith("-")]
    args = hydra_args(argv)
    overrides = args.overrides if args is not None else [a for a in argv if not a.startswith("-")]
    wants_resume = any(o.lower() in ("resume=true", "resume=1", "resume=yes") for o in overrides)
    if wants_resume and flags:
        fail(prog, f"resume=true continues one run and takes no {' '.join(flags)}: "
                   f"python -m {prog} resume=true hydra.run.dir=<run dir>")
    if wants_resume:
        return resume(overrides, argv, prog=prog, config_name=config_name, to_config=to_config, run=run)
    own_config = args is not None and args.config_name is None and args.config_path is None
    if own_config:
        with user_errors(prog):
            check_keys(overrides, job=job, schema=schema, hints=hints)
    runs = own_config and not (args.help or args.hydra_help or args.cfg or args.info or args.shell_completion
                               or args.experimental_rerun)
    if runs and args.multirun:
        with user_errors(prog, CONFIG_ERRORS):
            errors = sweep_errors(overrides, config_name=config_name, to_config=to_config,
                                  config_dir=args.config_dir, job=job)
        if errors:
            for line in errors:
                print(f"{prog}: error: {line}", file=sys.stderr)
            fail(prog, f"{len(errors)} problem{'s' * (len(errors) > 1)} found before the sweep started: "
                       "no job was launched")
    elif runs:
        with user_errors(prog, CONFIG_ERRORS):
            composed = compose(overrides, config_name, args.config_dir)
            to_config(OmegaConf.masked_copy(composed, [k for k in composed if k != "hydra"]))
            check_writable(run_dir_of(overrides, composed, job=job), "run folder")
    sys.argv = [sys.argv[0], *argv]
    launch()
    return 0
