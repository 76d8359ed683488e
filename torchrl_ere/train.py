"""Train an adversary with PPO, with or without ERE: ``python -m torchrl_ere.train [overrides]``.

With no overrides this is the main job: SumoAnts, ERE against zoo victim 1, 4.5-7.5 minutes on a
2-core CPU to itself, ending with the final win, tie and non-loss rates. Config groups (``conf/``; add your own with ``--config-dir <dir>``) map one to one
to components: ``env``, ``victim``, ``revision``, ``memory``, ``objective``, ``ppo``, ``logger``, ``experiment``.
``method`` picks a revision and an objective together (``ppo``, ``ere``, ``necsa``, ``guo``, ``wu``);
``sweep`` holds the paper's multiruns (``-m sweep=table8``; see :mod:`torchrl_ere.training.sweeps`).

Examples::

    python -m torchrl_ere.train                                   # the main job
    python -m torchrl_ere.train revision=none seed=1              # Gleave et al.'s PPO baseline
    python -m torchrl_ere.train experiment=paper env=KickAndDefend victim.spec=zoo:2
    python -m torchrl_ere.train -m revision.k=1,3,5 revision.group_size=50,100 revision.eps=0.05,0.1 seed=0,1,2 \\
        hydra/launcher=joblib                                     # a sweep, then: python -m torchrl_ere.report multirun/<date>
    python -m torchrl_ere.train -m sweep=table8 hydra/launcher=joblib   # Table 8: PPO / ERE / NECSA, 60 jobs
    python -m torchrl_ere.train resume=true hydra.run.dir=<run dir of a killed run>

Before Hydra starts (and makes the run folder) a single run's config is composed and validated, and
its files and run folder checked (:func:`torchrl_ere.hydra_cli.command`, shared with ``retrain``): a
user error is one line on stderr and exit status 2, and leaves no folder behind. A multirun (``-m``)
is checked the same way, every job of it before the first one starts: each bad job is one line (its
number, its overrides, what is wrong), exit status 2, no folder made. ``resume=true`` does not
relaunch Hydra: it continues the run under the config stored in its checkpoint
(:mod:`torchrl_ere.training.resume`), so the run's ``.hydra/`` stays as the first launch wrote it.
SIGTERM, SIGINT, SIGUSR1 or SIGUSR2 stops a run at the end of the iteration under way, checkpointed, with
one line giving the resume command (:class:`torchrl_ere.training.harness.RunLoop`); a submitit job requeued
after a pre-emption resumes by itself (:func:`torchrl_ere.hydra_cli.requeued`).
"""

from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import hydra  # noqa: E402
from hydra.core.hydra_config import HydraConfig  # noqa: E402
from omegaconf import DictConfig  # noqa: E402

from torchrl_ere import CONFIG_DIR  # noqa: E402
from torchrl_ere.cli import COMMAND_GROUPS, fail, user_errors  # noqa: E402
from torchrl_ere.hydra_cli import command, requeued, run_job  # noqa: E402
from torchrl_ere.training.config import TrainConfig, register_configs, to_train_config  # noqa: E402

PROG = "torchrl_ere.train"
#: The groups of ``config.yaml``'s defaults list (``--help`` lists them in this order).
COMMAND_GROUPS["train"] = {group: None for group in ("env", "victim", "revision", "memory", "objective", "ppo",
                                                     "logger", "experiment", "method", "sweep")}

#: What to say when one of retrain's keys is given to train.
HINTS = {"opponents": "opponents is retrain's group (python -m torchrl_ere.retrain adversary=<checkpoint> "
                      "opponents=single|dual)",
         "adversary": "a fixed adversary is retrain's (python -m torchrl_ere.retrain adversary=<checkpoint>)"}

register_configs()


# config_path is the configs' absolute path (``CONFIG_DIR``): a relative one would be looked up as the module
# ``torchrl_ere.conf`` when the function is not in ``__main__`` (the console scripts), which a checkout lacks.
@hydra.main(config_path=str(CONFIG_DIR), config_name="config", version_base="1.3")
def hydra_main(cfg: DictConfig) -> float:
    """Hydra's task (single runs and sweep jobs): validate, train, return the final win rate (a sweeper's objective)."""
    from torchrl_ere.training.loop import train

    if cfg.resume:
        fail(PROG, "resume=true continues one run: python -m torchrl_ere.train resume=true hydra.run.dir=<run dir>")
    with user_errors(PROG):
        train_cfg = to_train_config(cfg)
        train_cfg.check_machine()  # a job of a multirun on another machine (Slurm) is checked here
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    train_cfg = requeued(train_cfg, run_dir, prog=PROG, to_config=to_train_config)  # a pre-empted submitit job
    final = run_job(train_cfg, run_dir, prog=PROG, run=train)
    return float(final["win_rate"])


def main(argv: list[str] | None = None) -> int:
    """Command-line entry (also the ``torchrl_ere-train`` script)."""
    from torchrl_ere.training.loop import train

    return command(argv, prog=PROG, config_name="config", to_config=to_train_config, job="train", launch=hydra_main,
                   run=train, schema=TrainConfig, hints=HINTS)


if __name__ == "__main__":
    raise SystemExit(main())
