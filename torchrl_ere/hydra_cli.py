"""The Hydra commands' shared entry (``train``, ``retrain``): validate before Hydra makes any folder, resume.

:func:`command` is each command's ``main``: ``resume=true`` continues a run under its checkpoint's
config (:func:`resume`, :mod:`torchrl_ere.training.resume`); otherwise the overrides' keys
(:func:`check_keys`) and launcher (:func:`check_launcher`), the composed config (:func:`compose`) and what
it needs of this machine (device, logger package), or every job of a ``-m`` multirun (:func:`sweep_errors`),
and the run or sweep folder are checked, each problem one line on stderr and exit status 2
(:mod:`torchrl_ere.cli`), before the command's Hydra main runs.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import io
import re
import sys
import typing
from pathlib import Path

from hydra.errors import HydraException
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from torchrl_ere import CONFIG_DIR
from torchrl_ere.cli import (COMMAND_GROUPS, USER_ERRORS, check_writable, describe, did_you_mean, fail,
                             register_help_resolver, require_extra, user_errors)

#: Composition errors (unknown key or option, a value of the wrong type) are user errors too.
CONFIG_ERRORS = (HydraException, OmegaConfBaseException)
_SUBMITIT = "hydra_plugins.hydra_submitit_launcher"
#: The ``hydra/launcher`` options of the ``launchers`` extra and the plugin each needs.
EXTRA_LAUNCHERS = {"joblib": "hydra_plugins.hydra_joblib_launcher", "submitit_local": _SUBMITIT,
                   "submitit_slurm": _SUBMITIT, "submitit_slurm_cluster": _SUBMITIT}
#: Launchers whose jobs run on this machine: a multirun through them is checked against it (device, logger).
LOCAL_LAUNCHERS = ("hydra._internal.core_plugins.basic_launcher.BasicLauncher",
                   "hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher",
                   "hydra_plugins.hydra_submitit_launcher.submitit_launcher.LocalLauncher")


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
        cfg = hydra_compose(config_name, overrides=kept, return_hydra_config=True)
        check_options(cfg, kept, config_name)
    return cfg


def check_options(cfg: DictConfig, overrides: list[str], config_name: str) -> None:
    """Each ``group=option`` of ``overrides`` names an option that exists (while Hydra composes): Hydra skips a
    missing option of an optional group, so ``method=nope`` would train the default method."""
    choices = cfg.hydra.runtime.choices
    search_path = tuple(o for o in overrides if o.startswith("hydra.searchpath="))
    for override in overrides:
        group = override.lstrip("+").partition("=")[0]
        if group in choices and not group.startswith("hydra"):
            options = group_options_on(group, config_name, search_path)
            choice = choices[group]
            if choice not in options:
                raise ValueError(f"{override}: {group} has no option {choice!r}{did_you_mean(choice, options)}; "
                                 f"its options: {', '.join(sorted(options))}")


@functools.lru_cache(maxsize=None)
def group_options_on(group: str, config_name: str, search_path: tuple[str, ...]) -> tuple[str, ...]:
    """The options of ``group`` on the packaged configs plus ``search_path`` (``hydra.searchpath=`` overrides),
    as Hydra's config loader lists them; while Hydra is initialised, once per group (a sweep composes many jobs)."""
    from hydra.core.global_hydra import GlobalHydra

    loader = GlobalHydra.instance().config_loader()
    return tuple(loader.get_group_options(group, config_name=config_name, overrides=list(search_path)))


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
        cfg.check_machine()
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


def schema_fields(schema: type) -> dict[str, type]:
    """A config dataclass's fields and their types (annotations resolved)."""
    hints = typing.get_type_hints(schema)
    return {f.name: hints[f.name] for f in dataclasses.fields(schema)}


def unknown_key(schema: type, key: str) -> tuple[str, list[str]] | None:
    """The first prefix of the dotted ``key`` that the config dataclass ``schema`` lacks, with the keys its parent
    has; None when ``schema`` has it (below a value that is not a config class the schema says nothing)."""
    parts = key.split(".")
    node = schema
    for i, part in enumerate(parts):
        if not dataclasses.is_dataclass(node):
            return None
        fields = schema_fields(node)
        if part not in fields:
            return ".".join(parts[: i + 1]), list(fields)
        node = fields[part]
    return None


def check_keys(overrides: list[str], *, job: str, schema: type, hints: dict[str, str] | None = None) -> None:
    """Each override (``+key=...`` too; not ``~key``, ``hydra``) sets a key of ``schema`` or picks one of the
    command's groups: otherwise a ValueError naming what the command takes. Hydra would answer an unknown key with
    "append with +key=...", and then add the key to the config, where nothing reads it."""
    groups = list(COMMAND_GROUPS[job])
    fields = schema_fields(schema)
    keys = [name for name in fields if name not in groups]
    for override in overrides:
        if override.startswith("~") or override.lstrip("+").startswith(("hydra.", "hydra/", "hydra=")):
            continue
        key = override.lstrip("+").partition("=")[0]
        top = re.split(r"[./@]", key, maxsplit=1)[0]
        if top not in groups and top not in keys:
            hint = (hints or {}).get(top, "")
            raise ValueError(f"{job} has no {top!r} (in {override!r}){': ' + hint if hint else ''}; it takes the "
                             f"groups {', '.join(groups)} and the keys {', '.join(keys)} "
                             f"(python -m torchrl_ere.{job} --help)")
        missing = unknown_key(schema, key) if top in fields and "@" not in key else None
        if missing is not None:
            prefix, siblings = missing
            parent = prefix.rpartition(".")[0]
            raise ValueError(f"{job} has no {prefix!r} (in {override!r})"
                             f"{did_you_mean(prefix, [f'{parent}.{k}' for k in siblings])}; {parent} takes "
                             f"{', '.join(siblings)}")


def check_launcher(overrides: list[str]) -> None:
    """A ``hydra/launcher=`` of the ``launchers`` extra has its plugin installed (Hydra would say it cannot find
    the launcher's config)."""
    for override in overrides:
        key, _, value = override.lstrip("+").partition("=")
        if key == "hydra/launcher" and value in EXTRA_LAUNCHERS:
            require_extra("launchers", EXTRA_LAUNCHERS[value], needed_by=override)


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
    runs_here = OmegaConf.select(sweep_cfg, "hydra.launcher._target_") in LOCAL_LAUNCHERS
    errors = []
    for num, overrides_of_job in enumerate(jobs):
        try:
            composed = compose(overrides_of_job, config_name, config_dir)
            config = to_config(OmegaConf.masked_copy(composed, [k for k in composed if k != "hydra"]))
            if runs_here:
                config.check_machine()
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
            check_launcher(overrides)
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
            to_config(OmegaConf.masked_copy(composed, [k for k in composed if k != "hydra"])).check_machine()
            check_writable(run_dir_of(overrides, composed, job=job), "run folder")
    sys.argv = [sys.argv[0], *argv]
    launch()
    return 0
