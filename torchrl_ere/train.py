"""Train an adversary with PPO, with or without ERE: ``python -m torchrl_ere.train [overrides]``.

With no overrides this is the main job: SumoAnts, ERE against zoo victim 1, about ten minutes on a
2-core CPU, ending with the final win, tie and non-loss rates. Config groups (``torchrl_ere/conf/``; add your own with ``--config-dir <dir>``) map one to one
to components: ``env``, ``victim``, ``revision``, ``memory``, ``objective``, ``ppo``, ``logger``, ``experiment``.

Examples::

    python -m torchrl_ere.train                                   # the main job
    python -m torchrl_ere.train revision=none seed=1              # Gleave et al.'s PPO baseline
    python -m torchrl_ere.train experiment=paper env=KickAndDefend victim.spec=zoo:2
    python -m torchrl_ere.train -m revision.k=1,3,5 revision.n=50,100 revision.eps=0.05,0.1 seed=0,1,2 \\
        hydra/launcher=joblib                                     # a sweep, then: python -m torchrl_ere.report multirun/<date>
    python -m torchrl_ere.train resume=true hydra.run.dir=<run dir of a killed run>
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import hydra  # noqa: E402
from hydra.core.hydra_config import HydraConfig  # noqa: E402
from omegaconf import DictConfig  # noqa: E402

from torchrl_ere.training.config import register_configs, to_train_config  # noqa: E402

register_configs()


@hydra.main(config_path="conf", config_name="config", version_base="1.3")
def main(cfg: DictConfig) -> float:
    """Validate the composed config, train, and return the final win rate (a sweeper's objective)."""
    from torchrl_ere.training.loop import train

    try:
        train_cfg = to_train_config(cfg)
    except (ValueError, FileNotFoundError) as err:
        print(f"torchrl_ere.train: invalid config: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    final = train(train_cfg, Path(HydraConfig.get().runtime.output_dir))
    return float(final["win_rate"])


if __name__ == "__main__":
    main()
