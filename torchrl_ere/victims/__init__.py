"""The published zoo agents as PyTorch policies, and the other players the games embed.

Every player follows the victim protocol: ``td = player(td)`` reads ``"observation"`` and
``"is_init"`` and writes ``"action"``, keeping any recurrent state in the same tensordict.
"""

from torchrl_ere.victims.masking import MaskedVictim, mask_indices
from torchrl_ere.victims.players import (
    PLAYER_KINDS,
    GameInfo,
    RandomPlayer,
    ZeroPlayer,
    game_info,
    make_player,
    register_player,
)
from torchrl_ere.victims.policies import ZooLSTMPolicy, ZooMLPPolicy, ZooPolicy, build_zoo_policy, tf_lstm_to_torch
from torchrl_ere.victims.zoo import (
    GAME_ARCHITECTURES,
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
    "GAME_ARCHITECTURES", "PLAYER_KINDS", "ZOO_AGENTS", "ZOO_SHA256", "Architecture", "GameInfo",
    "MaskedVictim", "RandomPlayer", "ZeroPlayer", "ZooAgent", "ZooFileError", "ZooLSTMPolicy",
    "ZooMLPPolicy", "ZooPolicy", "build_zoo_policy", "default_zoo_dir", "game_info", "load_zoo_params",
    "make_player", "mask_indices", "register_player", "tf_lstm_to_torch", "zoo_agent", "zoo_versions",
]
