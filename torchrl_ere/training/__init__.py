"""Training, evaluation and reporting pieces behind the ``train`` / ``evaluate`` / ``report`` commands.

The run's config composed from the components' own configs (``config``), the policy objectives
(``objectives``: PPO, with Guo et al.'s in ``guo`` and Wu et al.'s in ``wu``, on ``objective_base``), the
setup chain (``builders``), the loop (``loop``) on the run's harness (``harness``: counters, checkpoints,
stop signals, shared with victim retraining), training-time normalisation (``normalization``), atomic
checkpoints (``checkpoint``), outcome rates with confidence intervals (``metrics``), evaluation
(``evaluation``) and the aggregation of runs into the paper's tables and curves (``aggregation``). A
trained adversary as a player is :func:`torchrl_ere.victims.load_adversary_policy`.
"""

from torchrl_ere.training.checkpoint import load_checkpoint, save_checkpoint
from torchrl_ere.training.config import TrainConfig, method_name, register_configs, to_train_config
from torchrl_ere.training.metrics import outcome_rates, wilson_interval


def __getattr__(name: str):
    # The loop loads on first use: it imports the modules below it (sweeps among them), which then run
    # as ``python -m torchrl_ere.training.<module>`` without runpy's "found in sys.modules" warning.
    if name == "train":
        from torchrl_ere.training.loop import train

        return train
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "TrainConfig", "load_checkpoint", "method_name", "outcome_rates", "register_configs", "save_checkpoint",
    "to_train_config", "train", "wilson_interval",
]
