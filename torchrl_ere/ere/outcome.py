"""OutcomeInfoReader: the episode outcome from a Gym env's ``info``, for TorchRL's ``GymEnv``.

The revision reads each episode's outcome at ``("next", "outcome")``. TorchRL's
``default_info_dict_reader(["outcome"])`` fills a missing key with 0, a tie, so an env that reports no
outcome (HalfCheetah, a typo in the key) trains on as if every episode were tied and ``two_case`` revises
nothing. This reader fails instead, at the first reset or step whose ``info`` lacks it.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.data import Unbounded
from torchrl.envs import default_info_dict_reader


class OutcomeInfoReader(default_info_dict_reader):
    """Reads ``info[key]`` (+1 win, -1 loss, 0 tie; 0 before the last step) into ``key``, as int64; raises
    ``KeyError`` at the first ``reset`` or ``step`` whose ``info`` has no ``key``, ``ValueError`` at a value
    outside {-1, 0, 1}.

    ``torchrl_ere``'s adversary Gymnasium ids report it at every reset and step.

    Examples:
        >>> import torchrl_ere
        >>> from torchrl.envs import GymEnv
        >>> env = GymEnv("torchrl_ere/SumoAnts-adversary-v0", victim="zero")
        >>> env = env.set_info_dict_reader(OutcomeInfoReader())
        >>> env.rollout(3)["next", "outcome"].reshape(-1).tolist()
        [0, 0, 0]
    """

    def __init__(self, key: str = "outcome"):
        if not isinstance(key, str) or not key:
            raise TypeError(f"OutcomeInfoReader key must be a non-empty string, got {key!r}")
        super().__init__([key], spec=[Unbounded((), dtype=torch.int64)])
        self.key = key

    def __call__(self, info_dict: dict | TensorDictBase, tensordict: TensorDictBase) -> TensorDictBase:
        mapping = isinstance(info_dict, (dict, TensorDictBase))
        if not mapping or self.key not in info_dict.keys():
            keys = sorted(info_dict.keys()) if mapping else type(info_dict).__name__
            raise KeyError(f"the env's info has no {self.key!r} (+1 win, -1 loss, 0 tie), which ERE's revision "
                           f"needs at each episode's end: this env does not report outcomes (info: {keys})")
        value = np.asarray(info_dict[self.key])
        if not np.isin(value, (-1, 0, 1)).all():
            raise ValueError(f"info[{self.key!r}] must be +1 (win), -1 (loss) or 0 (tie), got {value.tolist()}")
        return super().__call__({self.key: value.astype(np.int64)}, tensordict)

    def reset(self):
        """Keep the key and spec (``default_info_dict_reader.reset`` forgets both, to re-infer them)."""
