"""Training, evaluation and reporting pieces behind the ``train`` / ``evaluate`` / ``report`` commands.

Config schemas (``config``), the setup chain (``builders``), the loop (``loop``), VecNormalize-style
normalisers (``normalization``), checkpoints and trained adversaries as players (``checkpoint``),
outcome rates with confidence intervals (``metrics``), evaluation (``evaluation``) and multirun
reports (``reporting``).
"""

from torchrl_ere.training.checkpoint import AdversaryPlayer, load_adversary_policy, load_checkpoint, save_checkpoint
from torchrl_ere.training.config import TrainConfig, register_configs, to_train_config
from torchrl_ere.training.loop import train
from torchrl_ere.training.metrics import outcome_rates, wilson_interval

__all__ = [
    "AdversaryPlayer", "TrainConfig", "load_adversary_policy", "load_checkpoint", "outcome_rates",
    "register_configs", "save_checkpoint", "to_train_config", "train", "wilson_interval",
]
