"""Train an adversary with PPO, with or without ERE: ``python -m torchrl_ere.train [overrides]``.

With no overrides this is the main job: SumoAnts, ERE against zoo victim 1, about ten minutes on a
2-core CPU, ending with the final win, tie and non-loss rates. Config groups (``torchrl_ere/conf/``; add your own with ``--config-dir <dir>``) map one to one
to components: ``env``, ``victim``, ``revision``, ``memory``, ``objective``, ``ppo``, ``logger``, ``experiment``.
``method`` picks a revision and an objective together (``ppo``, ``ere``, ``necsa``, ``guo``, ``wu``);
``sweep`` holds the paper's multiruns (``-m sweep=table8``; see :mod:`torchrl_ere.training.sweeps`).

Examples::

    python -m torchrl_ere.train                                   # the main job
    python -m torchrl_ere.train revision=none seed=1              # Gleave et al.'s PPO baseline
    python -m torchrl_ere.train experiment=paper env=KickAndDefend victim.spec=zoo:2
    python -m torchrl_ere.train -m revision.k=1,3,5 revision.n=50,100 revision.eps=0.05,0.1 seed=0,1,2 \\
        hydra/launcher=joblib                                     # a sweep, then: python -m torchrl_ere.report multirun/<date>
    python -m torchrl_ere.train -m sweep=table8 hydra/launcher=joblib   # Table 8: PPO / ERE / NECSA, 60 jobs
    python -m torchrl_ere.train resume=true hydra.run.dir=<run dir of a killed run>

Before Hydra starts (and makes the run folder) a single run's config is composed and validated here,
and its files and run folder checked: a user error is one line on stderr and exit status 2, and
leaves no folder behind. ``resume=true`` does not relaunch Hydra: it continues the run under the
config stored in its checkpoint (:mod:`torchrl_ere.training.resume`), so the run's ``.hydra/`` stays
as the first launch wrote it.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import hydra  # noqa: E402
from hydra.core.hydra_config import HydraConfig  # noqa: E402
from hydra.errors import HydraException  # noqa: E402
from omegaconf import DictConfig, OmegaConf  # noqa: E402
from omegaconf.errors import OmegaConfBaseException  # noqa: E402

from torchrl_ere import CONFIG_DIR  # noqa: E402
from torchrl_ere.cli import check_writable, fail, user_errors  # noqa: E402
from torchrl_ere.training.config import register_configs, to_train_config  # noqa: E402

PROG = "torchrl_ere.train"
CONF_DIR = CONFIG_DIR
#: Composition errors (unknown key or option, a value of the wrong type) are user errors too.
CONFIG_ERRORS = (HydraException, OmegaConfBaseException)

register_configs()


@hydra.main(config_path="conf", config_name="config", version_base="1.3")
def hydra_main(cfg: DictConfig) -> float:
    """Hydra's task (single runs and sweep jobs): validate, train, return the final win rate (a sweeper's objective)."""
    from torchrl_ere.training.loop import train

    if cfg.resume:
        fail(PROG, "resume=true continues one run: python -m torchrl_ere.train resume=true hydra.run.dir=<run dir>")
    with user_errors(PROG):
        train_cfg = to_train_config(cfg)
    final = train(train_cfg, Path(HydraConfig.get().runtime.output_dir))
    return float(final["win_rate"])


def compose(overrides: list[str], config_name: str = "config") -> DictConfig:
    """The config Hydra would compose for ``overrides`` (``hydra.*`` left out), with the run folder."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return hydra_compose(config_name, overrides=[o for o in overrides if not o.startswith("hydra.")],
                             return_hydra_config=True)


def run_dir_of(overrides: list[str], cfg: DictConfig, job: str = "train") -> Path:
    """``hydra.run.dir``: as given on the command line, else the config's pattern resolved now."""
    given = [o.partition("=")[2] for o in overrides if o.startswith("hydra.run.dir=")]
    if given:
        return Path(given[-1])
    from hydra.core.utils import JobRuntime

    JobRuntime.instance().set("name", job)  # ${now:...} and ${hydra:...} resolve outside a launch too
    return Path(OmegaConf.select(cfg, "hydra.run.dir"))


def resume(overrides: list[str], argv: list[str], *, prog: str = PROG, config_name: str = "config",
           to_config=to_train_config, run=None) -> int:
    """Continue the run in ``hydra.run.dir`` under its own config (see :mod:`torchrl_ere.training.resume`);
    ``run(cfg, run_dir)`` is the command's loop (default: training)."""
    from torchrl_ere.training.resume import record_resume, requested_values, resume_config

    if run is None:
        from torchrl_ere.training.loop import train as run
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


def command(argv: list[str] | None, *, prog: str, config_name: str, to_config, job: str, launch, run=None) -> int:
    """A Hydra command's entry: ``resume=true`` continues a run (:func:`resume`); otherwise a single run is
    validated before Hydra makes its folder (sweeps validate per job), then ``launch()`` (the Hydra main) runs."""
    argv = list(sys.argv[1:] if argv is None else argv)
    flags = [a for a in argv if a.startswith("-")]
    overrides = [a for a in argv if not a.startswith("-")]
    wants_resume = any(o.lower() in ("resume=true", "resume=1", "resume=yes") for o in overrides)
    if wants_resume and flags:
        fail(prog, f"resume=true continues one run and takes no {' '.join(flags)}: "
                   f"python -m {prog} resume=true hydra.run.dir=<run dir>")
    if wants_resume:
        return resume(overrides, argv, prog=prog, config_name=config_name, to_config=to_config, run=run)
    if not flags:
        with user_errors(prog, CONFIG_ERRORS):
            composed = compose(overrides, config_name)
            to_config(OmegaConf.masked_copy(composed, [k for k in composed if k != "hydra"]))
            check_writable(run_dir_of(overrides, composed, job=job), "run folder")
    sys.argv = [sys.argv[0], *argv]
    launch()
    return 0


def main(argv: list[str] | None = None) -> int:
    """Command-line entry (also the ``torchrl_ere-train`` script)."""
    return command(argv, prog=PROG, config_name="config", to_config=to_train_config, job="train", launch=hydra_main)


if __name__ == "__main__":
    raise SystemExit(main())
