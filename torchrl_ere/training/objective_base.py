"""What the loops need of a policy objective (:class:`Objective`), and the checks its configs share.

The base of the objectives: :mod:`~torchrl_ere.training.guo` and :mod:`~torchrl_ere.training.wu` build
an :class:`Objective` beside their config and loss; :mod:`~torchrl_ere.training.objectives` (the Hydra
group ``objective``) picks one. Nothing here imports them.

Examples:
    >>> check_sizes([64, 0], "wu.model_hidden")
    Traceback (most recent call last):
    ...
    ValueError: objective.wu.model_hidden must be a non-empty list of positive sizes, got [64, 0]
"""

from __future__ import annotations

import math
from typing import Any, Callable, Sequence

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.objectives import LossModule


def check_finite(value: float, key: str, *, low: float | None = None, strict: bool = False) -> None:
    """``objective.<key>`` is a finite number (``>= low``, or ``> low`` when ``strict``), else a ValueError."""
    ok = isinstance(value, (int, float)) and math.isfinite(value)
    if ok and low is not None:
        ok = value > low if strict else value >= low
    if not ok:
        bound = "" if low is None else f" {'>' if strict else '>='} {low:g}"
        raise ValueError(f"objective.{key} must be a finite number{bound}, got {value!r}")


def check_sizes(value: Sequence[int], key: str) -> None:
    """``objective.<key>`` is a non-empty list of positive layer sizes, else a ValueError."""
    if len(value) < 1 or any(int(h) != h or h < 1 for h in value):
        raise ValueError(f"objective.{key} must be a non-empty list of positive sizes, got {list(value)}")


class Objective:
    """What the loop needs of an objective, built by :meth:`~torchrl_ere.training.objectives.ObjectiveConfig.make`.

    Args:
        loss: a ``LossModule`` whose ``"loss_*"`` terms the loop sums and trains with its optimiser.
        advantage: run once per batch, in place and without gradients, on the revised, scaled batch
            (``GAE``; Guo: both critics' GAE).
        extra: networks and statistics beyond the actor and the critic (checkpointed).
        fit: run after ``advantage`` on each batch: fits models with their own optimiser (its
            ``optimizer`` attribute, checkpointed) and returns metrics (Wu's surrogate and f).
    """

    def __init__(self, loss: LossModule, advantage: Callable[[TensorDictBase], Any], *,
                 extra: dict[str, nn.Module] | None = None, fit: Callable[[TensorDictBase], dict] | None = None):
        self.loss, self.advantage, self.fit = loss, advantage, fit
        self.extra = nn.ModuleDict(extra or {})

    def prepare(self, data: TensorDictBase) -> dict[str, float]:
        """The per-batch step before the PPO epochs; returns its metrics."""
        with torch.no_grad():
            self.advantage(data)
        return self.fit(data) if self.fit is not None else {}

    def parameters(self) -> list[nn.Parameter]:
        """The parameters the loop's optimiser trains: the loss's, less those ``fit`` trains."""
        groups = self.fit.optimizer.param_groups if self.fit is not None else []
        fitted = {id(param) for group in groups for param in group["params"]}
        return [param for param in self.loss.parameters() if id(param) not in fitted]

    def state_dict(self) -> dict[str, Any] | None:
        """The state beyond actor, critic and the loop's optimiser (None for ``ppo``)."""
        if not len(self.extra):
            return None
        return {"modules": self.extra.state_dict(),
                "fit_optimizer": None if self.fit is None else self.fit.optimizer.state_dict()}

    def load_state_dict(self, state: dict[str, Any] | None) -> None:
        if (state is None) != (not len(self.extra)):
            raise ValueError(f"objective state mismatch: the checkpoint has {'none' if state is None else 'some'}, "
                             f"this objective needs {sorted(self.extra) or 'none'}")
        if state is None:
            return
        self.extra.load_state_dict(state["modules"])
        if self.fit is not None:
            self.fit.optimizer.load_state_dict(state["fit_optimizer"])
