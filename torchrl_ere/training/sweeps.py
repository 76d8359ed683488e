"""Sweep presets (the Hydra group ``sweep``): the jobs a multirun launches, without launching it.

A preset ``conf/sweep/<name>.yaml`` sets ``hydra.sweeper.params`` (and ``experiment=paper``), so
``python -m torchrl_ere.train -m sweep=<name>`` runs one of the paper's tables with any launcher.
Command-line overrides are added to the preset's parameters as Hydra's basic sweeper adds them, a
key given on the command line replacing the preset's (``seed=0`` runs one seed of each cell).
``python -m torchrl_ere.training.sweeps sweep=table8 [overrides]`` prints the job count and each job's
overrides, after composing every job. ``python -m torchrl_ere.train -m ...`` validates every job this
way before the first one starts.

A job's run name carries the values its sweep varies (:func:`run_label`): the jobs of
``-m revision.k=1,3 revision.eps=0.05,0.1`` are ``SumoAnts__ere__zoo1__seed0__k=1,eps=0.05`` and so on.

Examples:
    >>> jobs = sweep_jobs(["sweep=table8", "seed=0"])
    >>> len(jobs), jobs[0]
    (12, ['env=YouShallNotPassHumans', 'method=ppo', 'seed=0', 'sweep=table8'])
    >>> swept_keys(["revision.k=1,3", "seed=0", "experiment=smoke"])
    ['revision.k']
    >>> run_label(TrainConfig(), ["revision.k=1", "revision.eps=0.05"])
    'SumoAnts__ere__zoo1__seed0__k=1,eps=0.05'
"""

from __future__ import annotations

import argparse
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from torchrl_ere import CONFIG_DIR
from torchrl_ere.cli import user_errors
from torchrl_ere.composition import CONFIG_ERRORS, compose
from torchrl_ere.training.config import TrainConfig, method_name, register_configs, structured, victim_name

BASIC_SWEEPER = "hydra._internal.core_plugins.basic_sweeper.BasicSweeper"
#: Overrides the base run name already tells apart (game, method, victim and its settings, seed), and the preset.
NAMED_KEYS = frozenset({"env", "env.name", "method", "revision", "revision.name", "objective", "objective.name",
                        "victim", "victim.spec", "victim.masked", "victim.deterministic", "seed", "sweep"})


def presets(config_dir: str | Path = CONFIG_DIR) -> list[str]:
    """The sweep presets shipped in ``conf/sweep``."""
    return sorted(p.stem for p in (Path(config_dir) / "sweep").glob("*.yaml"))


def _is_hydra(override: str) -> bool:
    return override.lstrip("+~").startswith(("hydra.", "hydra/"))


def sweep_config(overrides: list[str], config_dir: str | Path = CONFIG_DIR, config_name: str = "config") -> DictConfig:
    """The multirun's own config (``hydra.sweeper.params``, ``hydra.launcher``) for these overrides."""
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.types import RunMode

    register_configs()
    with initialize_config_dir(config_dir=str(config_dir), version_base="1.3"):
        return GlobalHydra.instance().config_loader().load_configuration(config_name, overrides,
                                                                          run_mode=RunMode.MULTIRUN)


def _split(sweep_params, overrides: list[str]) -> list[list[str]]:
    """Hydra's basic sweeper's jobs for a preset's ``hydra.sweeper.params`` and the command line's overrides
    (the ``hydra.*`` ones left out: they choose the launcher, they are not part of a job)."""
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser

    params = [f"{key}={value}" for key, value in (sweep_params or {}).items()]
    parsed = OverridesParser.create().parse_overrides(params + [o for o in overrides if not _is_hydra(o)])
    return BasicSweeper.split_arguments(parsed, None)[0]


def sweep_jobs(overrides: list[str], config_dir: str | Path = CONFIG_DIR, config_name: str = "config") -> list[list[str]]:
    """Each job's overrides for ``python -m torchrl_ere.train -m <overrides>``, in launch order.

    As Hydra's basic sweeper: the preset's ``hydra.sweeper.params`` then the command line's task
    overrides (``hydra.*`` and ``hydra/...`` choose the launcher, they are not part of a job).
    """
    cfg = sweep_config(overrides, config_dir, config_name)
    return _split(cfg.hydra.sweeper.params, overrides)


def expand_sweep(overrides: list[str], config_dir: str | Path = CONFIG_DIR,
                 config_name: str = "config") -> tuple[DictConfig, list[list[str]]] | None:
    """``(multirun config, jobs)`` of ``-m <overrides>``; None for a sweeper other than Hydra's basic one
    (an optimiser's sweeper picks its jobs as it goes)."""
    cfg = sweep_config(overrides, config_dir, config_name)
    if OmegaConf.select(cfg, "hydra.sweeper._target_") != BASIC_SWEEPER:
        return None
    return cfg, _split(cfg.hydra.sweeper.params, overrides)


def _key(override: str) -> str:
    return override.partition("=")[0].lstrip("+~")


def swept_keys(sweep_overrides: list[str], sweep_params=None) -> list[str]:
    """The keys whose value differs between the jobs of a multirun (its command line's task overrides and its
    preset's ``hydra.sweeper.params``), in launch order's key order."""
    jobs = _split(sweep_params, sweep_overrides)
    values: dict[str, set[str]] = {}
    for job in jobs:
        for override in job:
            values.setdefault(_key(override), set()).add(override.partition("=")[2])
    return [key for key, seen in values.items() if len(seen) > 1]


def job_swept_overrides(hydra_cfg=None) -> list[str]:
    """In a job of a Hydra multirun: the job's overrides of the keys its sweep varies (read from the sweep's
    ``multirun.yaml``, which Hydra writes before launching). Outside a multirun: ``[]``."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    if hydra_cfg is None:
        if not HydraConfig.initialized():
            return []
        hydra_cfg = HydraConfig.get()
    mode = hydra_cfg.mode
    if getattr(mode, "name", mode) != RunMode.MULTIRUN.name:  # the enum, or its name in a saved hydra.yaml
        return []
    # The job's folder is <sweep dir>/<subdir>: the nearest multirun.yaml above it is its sweep's.
    found = [d / "multirun.yaml" for d in list(Path(hydra_cfg.runtime.output_dir).parents)[:4]
             if (d / "multirun.yaml").is_file()]
    if not found:
        return []
    sweep = OmegaConf.load(found[0]).hydra
    keys = set(swept_keys(list(sweep.overrides.task), OmegaConf.select(sweep, "sweeper.params")))
    return [o for o in hydra_cfg.overrides.task if _key(o) in keys]


def _short(key: str) -> str:
    """``revision.k`` -> ``k``, ``objective.wu.coeff`` -> ``wu.coeff``; a group choice stays as it is."""
    return key.partition(".")[2] or key


def run_label(cfg: TrainConfig, swept_overrides: list[str] | None = None) -> str:
    """The run's name, ``<game>__<method>__<victim>__seed<s>``, followed by the values its sweep varies that
    the name does not already carry (``__k=1,eps=0.05``). ``swept_overrides``: the job's overrides of the
    swept keys; None: those of the Hydra multirun job this process runs (:func:`job_swept_overrides`)."""
    base = f"{cfg.env.name}__{method_name(cfg)}__{victim_name(cfg)}__seed{cfg.seed}"
    if swept_overrides is None:
        swept_overrides = job_swept_overrides()
    kept = [o for o in swept_overrides if _key(o) not in NAMED_KEYS]
    shorts = [_short(_key(o)) for o in kept]
    parts = [f"{short if shorts.count(short) == 1 else _key(o)}={o.partition('=')[2]}" for o, short in zip(kept, shorts)]
    return base + ("__" + ",".join(parts).replace("/", "_") if parts else "")


def compose_job(job: list[str]) -> TrainConfig:
    """The validated config of one job (what ``--cfg job`` prints; the zoo files are not checked)."""
    register_configs()
    cfg = compose(job)
    return structured(TrainConfig, OmegaConf.masked_copy(cfg, [k for k in cfg if k != "hydra"]))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m torchrl_ere.training.sweeps",
                                     description="Print the jobs of a multirun (e.g. sweep=table8) after composing each.")
    parser.add_argument("overrides", nargs="+", help=f"multirun overrides; presets: {', '.join(presets())}")
    args = parser.parse_args(argv)
    with user_errors("torchrl_ere.training.sweeps", CONFIG_ERRORS):
        jobs = sweep_jobs(args.overrides)
        for num, job in enumerate(jobs):
            compose_job(job)
            print(f"#{num}: {' '.join(job)}")
    print(f"{len(jobs)} jobs: python -m torchrl_ere.train -m {' '.join(args.overrides)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
