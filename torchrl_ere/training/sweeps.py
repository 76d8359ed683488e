"""Sweep presets (the Hydra group ``sweep``): the jobs a multirun launches, without launching it.

A preset ``conf/sweep/<name>.yaml`` sets ``hydra.sweeper.params`` (and ``experiment=paper``), so
``python -m torchrl_ere.train -m sweep=<name>`` runs one of the paper's tables with any launcher.
Command-line overrides are added to the preset's parameters as Hydra's basic sweeper adds them, a
key given on the command line replacing the preset's (``seed=0`` runs one seed of each cell).
``python -m torchrl_ere.training.sweeps sweep=table8 [overrides]`` prints the job count and each job's
overrides, after composing every job.

Examples:
    >>> jobs = sweep_jobs(["sweep=table8", "seed=0"])
    >>> len(jobs), jobs[0]
    (12, ['env=YouShallNotPassHumans', 'method=ppo', 'seed=0', 'sweep=table8'])
"""

from __future__ import annotations

import argparse
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from torchrl_ere import CONFIG_DIR
from torchrl_ere.training.config import TrainConfig, register_configs


def presets(config_dir: str | Path = CONFIG_DIR) -> list[str]:
    """The sweep presets shipped in ``conf/sweep``."""
    return sorted(p.stem for p in (Path(config_dir) / "sweep").glob("*.yaml"))


def _is_hydra(override: str) -> bool:
    return override.lstrip("+~").startswith(("hydra.", "hydra/"))


def sweep_config(overrides: list[str], config_dir: str | Path = CONFIG_DIR) -> DictConfig:
    """The multirun's own config (``hydra.sweeper.params``, ``hydra.launcher``) for these overrides."""
    from hydra import initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra
    from hydra.types import RunMode

    register_configs()
    with initialize_config_dir(config_dir=str(config_dir), version_base="1.3"):
        return GlobalHydra.instance().config_loader().load_configuration("config", overrides, run_mode=RunMode.MULTIRUN)


def sweep_jobs(overrides: list[str], config_dir: str | Path = CONFIG_DIR) -> list[list[str]]:
    """Each job's overrides for ``python -m torchrl_ere.train -m <overrides>``, in launch order.

    As Hydra's basic sweeper: the preset's ``hydra.sweeper.params`` then the command line's task
    overrides (``hydra.*`` and ``hydra/...`` choose the launcher, they are not part of a job).
    """
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser

    cfg = sweep_config(overrides, config_dir)
    params = [f"{key}={value}" for key, value in (cfg.hydra.sweeper.params or {}).items()]
    parsed = OverridesParser.create().parse_overrides(params + [o for o in overrides if not _is_hydra(o)])
    return BasicSweeper.split_arguments(parsed, None)[0]


def compose_job(job: list[str], config_dir: str | Path = CONFIG_DIR) -> TrainConfig:
    """The validated config of one job (what ``--cfg job`` prints; the zoo files are not checked)."""
    from hydra import compose, initialize_config_dir

    register_configs()
    with initialize_config_dir(config_dir=str(config_dir), version_base="1.3"):
        cfg: DictConfig = compose("config", overrides=job)
    return OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(TrainConfig), cfg))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m torchrl_ere.training.sweeps",
                                     description="Print the jobs of a multirun (e.g. sweep=table8) after composing each.")
    parser.add_argument("overrides", nargs="+", help=f"multirun overrides; presets: {', '.join(presets())}")
    args = parser.parse_args(argv)
    jobs = sweep_jobs(args.overrides)
    for num, job in enumerate(jobs):
        compose_job(job)
        print(f"#{num}: {' '.join(job)}")
    print(f"{len(jobs)} jobs: python -m torchrl_ere.train -m {' '.join(args.overrides)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
