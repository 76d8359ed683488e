"""Retrain a zoo victim against a fixed adversary: ``python -m torchrl_ere.retrain adversary=<checkpoint> [overrides]``.

The victim the adversary attacked starts from its published weights (actor and critic) and trains
with PPO (recurrent PPO for the LSTM victims of Sumo and KickAndDefend) while the adversary stays
fixed. ``opponents=single`` plays every episode against the adversary; ``opponents=dual`` each episode against
the adversary or the victim's zoo opponent, at random (Gleave et al.'s fine-tuning defenses). The
adversary's win / tie / loss / non-loss rates against the current victim are logged every iteration
(``adversary/*`` in ``metrics.jsonl``), and every ``evaluation.every`` iterations the victim plays its
original zoo opponent (``eval_zoo/*``). Groups: ``opponents``, ``objective``, ``ppo``, ``logger``,
``experiment``.

Examples::

    python -m torchrl_ere.retrain adversary=outputs/SumoAnts/ere/zoo1/seed0/<time>/checkpoint.pt
    python -m torchrl_ere.retrain adversary=<run dir> opponents=dual experiment=paper
    python -m torchrl_ere.retrain -m adversary=<run dir> opponents=single,dual seed=0,1,2 hydra/launcher=joblib
    python -m torchrl_ere.retrain resume=true hydra.run.dir=<run dir of a killed run>
    python -m torchrl_ere.report multirun/<date>        # Table 7 and the Figure 3 curves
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
from torchrl_ere.defense.config import RetrainConfig, register_configs, to_retrain_config  # noqa: E402

PROG = "torchrl_ere.retrain"
CONFIG_NAME = "retrain"
#: The groups of ``retrain.yaml``'s defaults list; the victim trains with PPO, so ``objective`` is ``ppo`` only.
COMMAND_GROUPS["retrain"] = {"opponents": None, "objective": ("ppo",), "ppo": None, "logger": None, "experiment": None}
_FROM_CHECKPOINT = "the game, the sides and the victim come from the adversary checkpoint"
#: What to say when a train-only group or key is given to retrain.
HINTS = {"env": _FROM_CHECKPOINT,
         "victim": f"{_FROM_CHECKPOINT} (victim_version=<v> retrains another zoo version)",
         **{group: f"retrain trains the zoo victim with PPO; {group} is a group of train"
            for group in ("revision", "memory", "method", "sweep")}}

register_configs()


# An absolute config_path, as train's (a relative one fails in the console script).
@hydra.main(config_path=str(CONFIG_DIR), config_name=CONFIG_NAME, version_base="1.3")
def hydra_main(cfg: DictConfig) -> float:
    """Hydra's task: validate, retrain, return the adversary's lowest win rate (a sweeper's objective)."""
    from torchrl_ere.defense.loop import retrain

    if cfg.resume:
        fail(PROG, "resume=true continues one run: python -m torchrl_ere.retrain resume=true hydra.run.dir=<run dir>")
    with user_errors(PROG):
        retrain_cfg = to_retrain_config(cfg)
        retrain_cfg.check_machine()  # a job of a multirun on another machine (Slurm) is checked here
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    retrain_cfg = requeued(retrain_cfg, run_dir, prog=PROG, to_config=to_retrain_config)  # a pre-empted submitit job
    final = run_job(retrain_cfg, run_dir, prog=PROG, run=retrain)
    return float(final.get("lowest_win_rate", float("nan")))


def main(argv: list[str] | None = None) -> int:
    """Command-line entry (also the ``torchrl_ere-retrain`` script); resume and validation as in ``train``."""
    from torchrl_ere.defense.loop import retrain

    return command(argv, prog=PROG, config_name=CONFIG_NAME, to_config=to_retrain_config, job="retrain",
                   launch=hydra_main, run=retrain, schema=RetrainConfig, hints=HINTS)


if __name__ == "__main__":
    raise SystemExit(main())
