"""Retrain a zoo victim against a fixed adversary: ``python -m torchrl_ere.retrain adversary=<checkpoint> [overrides]``.

The victim the adversary attacked starts from its published weights (actor and critic) and trains
with PPO (recurrent PPO for the LSTM victims of Sumo and KickAndDefend) while the adversary stays
fixed. ``mode=single`` plays every episode against the adversary; ``mode=dual`` each episode against
the adversary or the victim's zoo opponent, at random (Gleave et al.'s fine-tuning defenses). The
adversary's win / tie / loss / non-loss rates against the current victim are logged every iteration
(``adversary/*`` in ``metrics.jsonl``), and every ``evaluation.every`` iterations the victim plays its
original zoo opponent (``eval_zoo/*``). Groups: ``mode``, ``objective``, ``ppo``, ``logger``,
``experiment``.

Examples::

    python -m torchrl_ere.retrain adversary=outputs/SumoAnts/ere/zoo1/seed0/<time>/checkpoint.pt
    python -m torchrl_ere.retrain adversary=<run dir> mode=dual experiment=paper
    python -m torchrl_ere.retrain -m adversary=<run dir> mode=single,dual seed=0,1,2 hydra/launcher=joblib
    python -m torchrl_ere.retrain resume=true hydra.run.dir=<run dir of a killed run>
    python -m torchrl_ere.report multirun/<date>        # Table 7 and the Figure 3 curves
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import hydra  # noqa: E402
from hydra.core.hydra_config import HydraConfig  # noqa: E402
from omegaconf import DictConfig, OmegaConf  # noqa: E402

from torchrl_ere.cli import check_writable, fail, user_errors  # noqa: E402
from torchrl_ere.defense.config import register_configs, to_retrain_config  # noqa: E402
from torchrl_ere.train import CONFIG_ERRORS, compose, run_dir_of  # noqa: E402

PROG = "torchrl_ere.retrain"
CONFIG_NAME = "retrain"

register_configs()


@hydra.main(config_path="conf", config_name=CONFIG_NAME, version_base="1.3")
def hydra_main(cfg: DictConfig) -> float:
    """Hydra's task: validate, retrain, return the adversary's lowest win rate (a sweeper's objective)."""
    from torchrl_ere.defense.loop import retrain

    if cfg.resume:
        fail(PROG, "resume=true continues one run: python -m torchrl_ere.retrain resume=true hydra.run.dir=<run dir>")
    with user_errors(PROG):
        retrain_cfg = to_retrain_config(cfg)
    final = retrain(retrain_cfg, Path(HydraConfig.get().runtime.output_dir))
    return float(final.get("lowest_win_rate", float("nan")))


def resume(overrides: list[str], argv: list[str]) -> int:
    """Continue the run in ``hydra.run.dir`` under the config in its checkpoint (as ``train`` does)."""
    from torchrl_ere.defense.loop import retrain
    from torchrl_ere.training.resume import record_resume, requested_values, resume_config

    run_dir = [o.partition("=")[2] for o in overrides if o.startswith("hydra.run.dir=")]
    if not run_dir:
        fail(PROG, "resume=true needs the run folder: python -m torchrl_ere.retrain resume=true hydra.run.dir=<run dir>")
    run_dir = Path(run_dir[-1])
    with user_errors(PROG, CONFIG_ERRORS):
        if not run_dir.is_dir():
            raise FileNotFoundError(f"no run folder {str(run_dir)!r} to resume")
        check_writable(run_dir, "run folder")
        composed = OmegaConf.to_container(compose(overrides, CONFIG_NAME), resolve=False)
        composed.pop("hydra", None)
        requested = requested_values(OmegaConf.to_container(OmegaConf.create(composed), resolve=True), overrides)
        cfg, changes, state = resume_config(run_dir, requested, resume_from=requested.get("resume_from"),
                                            to_config=to_retrain_config)
        record_resume(run_dir, state, changes, argv)
    if changes:
        print(f"[torchrl_ere] resume changes {', '.join(f'{k}: {a!r} -> {b!r}' for k, (a, b) in changes.items())}")
    retrain(cfg, run_dir)
    return 0


def main(argv: list[str] | None = None) -> int:
    """Command-line entry (also the ``torchrl_ere-retrain`` script)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    flags = [a for a in argv if a.startswith("-")]
    overrides = [a for a in argv if not a.startswith("-")]
    wants_resume = any(o.lower() in ("resume=true", "resume=1", "resume=yes") for o in overrides)
    if wants_resume and flags:
        fail(PROG, f"resume=true continues one run and takes no {' '.join(flags)}: "
                   "python -m torchrl_ere.retrain resume=true hydra.run.dir=<run dir>")
    if wants_resume:
        return resume(overrides, argv)
    if not flags:  # a single run: validate before Hydra makes its folder (sweeps validate per job)
        with user_errors(PROG, CONFIG_ERRORS):
            composed = compose(overrides, CONFIG_NAME)
            to_retrain_config(OmegaConf.masked_copy(composed, [k for k in composed if k != "hydra"]))
            check_writable(run_dir_of(overrides, composed, job="retrain"), "run folder")
    sys.argv = [sys.argv[0], *argv]
    hydra_main()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
