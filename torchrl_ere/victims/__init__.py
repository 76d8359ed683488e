"""The published zoo agents as PyTorch policies, and the other players the games embed.

Every player follows the victim protocol: ``td = player(td)`` reads ``"observation"`` and
``"is_init"`` and writes ``"action"``, keeping any recurrent state in the same tensordict.
A trained adversary is a player too (``adversary``): its network, normaliser and checkpoint reader
live here, below the training stack that writes them.
"""

from torchrl_ere.victims.adversary import (
    FORMAT_VERSION,
    AdversaryPlayer,
    CheckpointError,
    GaussianPolicyNet,
    load_adversary_policy,
    read_checkpoint,
)
from torchrl_ere.victims.config import VictimConfig
from torchrl_ere.victims.masking import MaskedVictim, mask_indices
from torchrl_ere.victims.normalization import ObservationNormalizer, RunningMeanStd
from torchrl_ere.victims.players import (
    PLAYER_KINDS,
    PlayerSpec,
    RandomPlayer,
    ZeroPlayer,
    check_player,
    make_player,
    parse_player_spec,
    register_player,
)
from torchrl_ere.victims.policies import ZooLSTMPolicy, ZooMLPPolicy, ZooPolicy, build_zoo_policy, tf_lstm_to_torch
from torchrl_ere.victims.zoo import (
    ZOO_AGENTS,
    ZOO_SHA256,
    Architecture,
    ZooAgent,
    ZooFileError,
    default_zoo_dir,
    load_zoo_params,
    zoo_agent,
    zoo_versions,
)

__all__ = [
    "FORMAT_VERSION", "PLAYER_KINDS", "ZOO_AGENTS", "ZOO_SHA256", "AdversaryPlayer",
    "Architecture", "CheckpointError", "GaussianPolicyNet", "MaskedVictim", "ObservationNormalizer",
    "PlayerSpec", "RandomPlayer", "RunningMeanStd", "VictimConfig", "ZeroPlayer", "ZooAgent", "ZooFileError",
    "ZooLSTMPolicy", "ZooMLPPolicy", "ZooPolicy", "build_zoo_policy", "check_player", "default_zoo_dir",
    "load_adversary_policy", "load_zoo_params", "make_player", "mask_indices", "parse_player_spec",
    "read_checkpoint", "register_player", "tf_lstm_to_torch", "zoo_agent", "zoo_versions",
]
