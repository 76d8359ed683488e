"""Config of a victim-retraining run (the root of ``python -m torchrl_ere.retrain``).

The game, the sides and the victim come from the adversary checkpoint: the retrained victim is the zoo
agent that adversary attacked (``victim_version`` picks another), on the victim's side; the adversary
is embedded. PPO's optimisation (``ppo``: lr, epochs, minibatches, GAE, reward scaling), the
objective, the logger and the run's scale (``experiment``) are the training run's own groups; the
networks are the zoo agent's (``ppo.hidden``, ``ppo.init_log_std`` and ``ppo.norm_obs`` do not apply:
the zoo's frozen observation filter stays in front).

Examples:
    >>> OpponentsConfig(name="dual").adversary_prob
    0.5
    >>> OpponentsConfig(name="triple")
    Traceback (most recent call last):
    ...
    ValueError: opponents.name: unknown opponents 'triple'; valid: single, dual
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Optional

from torchrl_ere.games.rewards import REWARD_MODES
from torchrl_ere.training.config import RunConfig, TrainConfig, require, structured, victim_label
from torchrl_ere.victims.players import PlayerSpec, parse_player_spec

OPPONENTS = ("single", "dual")


@dataclass
class OpponentsConfig:
    """Who the victim plays while it is retrained (the group ``opponents``: Gleave et al.'s fine-tuning modes)."""

    name: str = "single"
    """single: every episode against the adversary; dual: each episode against the adversary or the
    victim's zoo opponent, drawn at random."""
    adversary_prob: float = 0.5
    """dual: probability that an episode is played against the adversary."""

    def __post_init__(self):
        require(self.name in OPPONENTS,
                f"opponents.name: unknown opponents {self.name!r}; valid: {', '.join(OPPONENTS)}")
        require(0 < self.adversary_prob <= 1, f"opponents.adversary_prob must be in (0, 1], got {self.adversary_prob}")

    @property
    def probs(self) -> list[float]:
        """Probabilities of (adversary, zoo opponent)."""
        return [1.0] if self.name == "single" else [self.adversary_prob, 1 - self.adversary_prob]


@dataclass
class DefenseEvalConfig:
    """Periodic evaluation of the retrained victim against its original zoo opponent."""

    every: int = 10
    """Iterations between evaluations (also one before the first update and one at the end); 0 = never."""
    episodes: int = 50
    games: int = 8


@dataclass
class DefenseConfig:
    """Who the retrained victim plays and how it is rewarded and evaluated."""

    adversary: str = "???"
    """The fixed adversary: a training checkpoint (or its run directory)."""
    opponents: OpponentsConfig = field(default_factory=OpponentsConfig)
    victim_version: Optional[int] = None
    """Zoo version of the victim to retrain; null = the zoo victim the adversary was trained against."""
    zoo_opponent: str = "zoo:1"
    """The victim's original opponent (dual mode and the periodic evaluation): a player spec on the
    adversary's side."""
    adversary_deterministic: bool = False
    """The adversary's mean action instead of a sample (Gleave et al. play stochastic policies)."""
    reward: str = "sparse"
    """The victim's training reward: sparse, dense or anneal (see env.reward)."""
    anneal_frames: int = 0
    sequence_length: Optional[int] = None
    """Recurrent (LSTM) victims: frames per training sequence; null = each game's whole share of a batch
    (stable-baselines' recurrent PPO2). Must divide it."""
    zoo_dir: Optional[str] = None
    """Directory of the published zoo agents; None = $TORCHRL_ERE_ZOO."""
    evaluation: DefenseEvalConfig = field(default_factory=DefenseEvalConfig)


@dataclass
class RetrainConfig(RunConfig, DefenseConfig):
    """The whole retraining run (root of ``retrain.yaml``): the defense, then the run's fields
    (:class:`~torchrl_ere.training.config.RunConfig`)."""

    def __post_init__(self):
        super().__post_init__()
        require(self.reward in REWARD_MODES, f"reward: unknown reward {self.reward!r}; valid: {', '.join(REWARD_MODES)}")
        require(self.reward != "anneal" or self.anneal_frames > 0, "reward=anneal needs anneal_frames > 0")
        require(self.victim_version is None or self.victim_version >= 1,
                f"victim_version must be null or >= 1, got {self.victim_version}")
        require(self.experiment.collector == "single", "retrain collects in the training process: "
                f"experiment.collector must be single, got {self.experiment.collector!r}")
        require(self.sequence_length is None or self.sequence_length >= 1,
                f"sequence_length must be null or >= 1, got {self.sequence_length}")
        require(self.sequence_length is None or self.experiment.frames_per_game % self.sequence_length == 0,
                f"sequence_length ({self.sequence_length}) must divide the {self.experiment.frames_per_game} frames "
                "each game plays per batch (experiment.frames_per_batch / games)")
        for key in ("every", "episodes", "games"):
            require(getattr(self.evaluation, key) >= (0 if key == "every" else 1),
                   f"evaluation.{key} must be >= {0 if key == 'every' else 1}, got {getattr(self.evaluation, key)}")
        require(self.objective.name == "ppo", f"objective.name: victim retraining trains with ppo (Gleave et al.'s "
                f"fine-tuning), got {self.objective.name!r}")
        try:
            parse_player_spec(self.zoo_opponent)
        except ValueError as err:
            raise ValueError(f"zoo_opponent: {err}") from None

    def adversary_config(self) -> TrainConfig:
        """The adversary's training config (from its checkpoint)."""
        from torchrl_ere.training.evaluation import config_of

        return config_of(self.adversary)

    def check_files(self) -> None:
        """The adversary checkpoint, the victim's and the zoo opponent's zoo files exist."""
        from torchrl_ere.victims.players import check_player

        adv = self.adversary_config()
        adversary, victim = adv.env.sides()
        check_player(self.victim_spec(adv), adv.env.name, victim, zoo_dir=self.zoo_dir)
        check_player(self.zoo_opponent, adv.env.name, adversary, zoo_dir=self.zoo_dir)

    def victim_spec(self, adv: TrainConfig) -> PlayerSpec:
        """The zoo victim to retrain (``zoo:<version>``)."""
        if self.victim_version is not None:
            return PlayerSpec("zoo", version=self.victim_version)
        if adv.victim.player.kind != "zoo":
            raise ValueError(f"adversary {self.adversary} was trained against {adv.victim.spec!r}, not a zoo agent: "
                             "give the zoo victim to retrain with victim_version=<v>")
        return adv.victim.player


def retrain_target(adversary: str, victim_version: Any = None) -> str:
    """``<game>/<victim>`` of a retraining run, for its folder (``${retrain_target:${adversary},${victim_version}}``
    in ``retrain.yaml``): the adversary checkpoint's game and the zoo victim retrained (``zoo1``)."""
    adv = RetrainConfig(adversary=str(adversary)).adversary_config()
    spec = adv.victim.spec if victim_version in (None, "None", "null") else f"zoo:{int(victim_version)}"
    return f"{adv.env.name}/{victim_label(spec)}"


def register_configs() -> None:
    """Store the root schema as ``retrain_schema`` and the ``${retrain_target:...}`` resolver (idempotent)."""
    from hydra.core.config_store import ConfigStore
    from omegaconf import OmegaConf

    ConfigStore.instance().store(name="retrain_schema", node=RetrainConfig)
    if not OmegaConf.has_resolver("retrain_target"):
        OmegaConf.register_new_resolver("retrain_target", retrain_target)


def to_retrain_config(cfg: Any) -> RetrainConfig:
    """Composed DictConfig (or a RetrainConfig) -> validated dataclasses; checks the files once."""
    if not isinstance(cfg, RetrainConfig):
        try:
            cfg = structured(RetrainConfig, cfg)
        except Exception as err:
            if "missing mandatory value: adversary" in str(err).lower():
                raise ValueError("adversary=<checkpoint> is required (a trained adversary's checkpoint or run "
                                 "folder)") from None
            raise
    cfg.check_files()
    return cfg
