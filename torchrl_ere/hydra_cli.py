"""The Hydra commands' shared entry (``train``, ``retrain``): validate before Hydra makes any folder, resume.

:func:`command` is each command's ``main``: ``resume=true`` continues a run under its checkpoint's
config (:func:`resume`, :mod:`torchrl_ere.training.resume`); otherwise the overrides' keys
(:func:`check_keys`) and launcher (:func:`check_launcher`), the composed config
(:func:`~torchrl_ere.composition.compose`) and what
it needs of this machine (device, logger package), or every job of a ``-m`` multirun (:func:`sweep_errors`),
and the run or sweep folder are checked, each problem one line on stderr and exit status 2
(:mod:`torchrl_ere.cli`), before the command's Hydra main runs. There a submitit job requeued after a
pre-emption resumes (:func:`requeued`), and the run goes through :func:`run_job`: an output it cannot write
(a full disk) is one line and exit status 2.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import os
import re
import signal
import sys
import typing
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from torchrl_ere.cli import (COMMAND_GROUPS, USER_ERRORS, OutputError, check_writable, describe, did_you_mean, fail,
                             register_help_resolver, require_extra, user_errors)
from torchrl_ere.composition import CONFIG_ERRORS, compose, search_path_override

_SUBMITIT = "hydra_plugins.hydra_submitit_launcher"
#: The ``hydra/launcher`` options of the ``launchers`` extra and the plugin each needs.
EXTRA_LAUNCHERS = {"joblib": "hydra_plugins.hydra_joblib_launcher", "submitit_local": _SUBMITIT,
                   "submitit_slurm": _SUBMITIT, "submitit_slurm_cluster": _SUBMITIT}
#: Launchers whose jobs run on this machine: a multirun through them is checked against it (device, logger).
LOCAL_LAUNCHERS = ("hydra._internal.core_plugins.basic_launcher.BasicLauncher",
                   "hydra_plugins.hydra_joblib_launcher.joblib_launcher.JoblibLauncher",
                   "hydra_plugins.hydra_submitit_launcher.submitit_launcher.LocalLauncher")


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
    run_job(cfg, run_dir, prog=prog, run=run)
    return 0


def run_job(cfg, run_dir: Path, *, prog: str, run):
    """``run(cfg, run_dir)``, the command's loop, with an output it cannot write (a full disk) as one line and
    exit status 2 (the line says which checkpoint is whole)."""
    try:
        return run(cfg, run_dir)
    except OutputError as err:
        fail(prog, err)


def requeued(cfg, run_dir: Path, *, prog: str, to_config):
    """``cfg``, or in a submitit job requeued after a pre-emption or a time limit, the resume of its run.

    submitit's ``checkpoint()`` (Hydra's submitit launchers) resubmits the same call, so a requeued job
    is a submitit job (``SUBMITIT_EXECUTOR`` set) whose run folder already holds a checkpoint: it resumes
    under that checkpoint's config as ``resume=true`` would (a config that differs in what it trains is
    refused; ``to_config`` validates), recorded in ``resumes.jsonl``. Call within Hydra's job.
    """
    from hydra.core.hydra_config import HydraConfig

    from torchrl_ere.training.checkpoint import CHECKPOINT_NAME
    from torchrl_ere.training.resume import flatten, record_resume, resume_config

    if not (os.environ.get("SUBMITIT_EXECUTOR") and (run_dir / CHECKPOINT_NAME).is_file()):
        return cfg
    with user_errors(prog, CONFIG_ERRORS):
        requested = {k: v for k, v in flatten(dataclasses.asdict(cfg)).items() if k not in ("resume", "resume_from")}
        cfg, changes, state = resume_config(run_dir, requested, to_config=to_config)
        record_resume(run_dir, state, changes, list(HydraConfig.get().overrides.task))
    return cfg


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
        with interrupted_outside_training(prog):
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
    with interrupted_outside_training(prog):
        launch()
    return 0


@contextlib.contextmanager
def interrupted_outside_training(prog: str):
    """Ctrl-C while a command sets up or winds down (the training iterations take it themselves, see
    :class:`torchrl_ere.training.harness.RunLoop`): one line and exit status 130, not a traceback."""
    try:
        yield
    except KeyboardInterrupt:
        print(f"{prog}: interrupted (SIGINT) outside the training iterations; a checkpoint in the run folder, if "
              f"any, is whole: python -m {prog} resume=true hydra.run.dir=<run dir>", file=sys.stderr, flush=True)
        raise SystemExit(128 + signal.SIGINT) from None
