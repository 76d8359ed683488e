"""RevisedCollector: a TorchRL ``Collector`` that yields revised batches of a fixed size.

The revision returns only finished episodes, so its output per collected batch varies in size (and
is empty while every episode is still running). Loops written for a collector's fixed-size batches,
such as TorchRL's own ``sota-implementations/ppo/ppo_mujoco.py`` (a buffer of ``frames_per_batch``
rows extended once per epoch, ``frames_per_batch // mini_batch_size`` updates per epoch), then
train on stale rows or fail. This collector keeps collecting until it holds ``frames_per_batch``
revised steps and yields exactly that many, in finishing order, so such a loop trains unchanged.
"""

from __future__ import annotations

from typing import Iterator

import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector

from torchrl_ere.ere.revision import RewardRevision


#: Updates the policy had had when a step was collected (one per yielded batch, as a PPO loop does).
POLICY_VERSION_KEY = ("collector", "policy_version")


def stamp_policy_version(batch: TensorDictBase, version: int) -> TensorDictBase:
    """``batch`` with every step's :data:`POLICY_VERSION_KEY` set to ``version`` (in place)."""
    return batch.set(POLICY_VERSION_KEY, torch.full(batch.shape, version))


class RevisedCollector(Collector):
    """``Collector`` whose batches are ERE-revised finished episodes, exactly ``frames_per_batch`` steps each.

    Every collected batch goes through ``revision.revise`` once; the revised steps queue up, in
    finishing order, and leave in batches of ``frames_per_batch`` flat rows. Each step of a finished
    episode is yielded exactly once; an episode may span two consecutive batches (GAE bootstraps at
    the cut with the value of the next state, as it does at any collector's batch boundary).
    ``len(collector)`` is ``ceil(total_frames / frames_per_batch)`` batches, so a loop counting
    ``data.numel()`` counts the frames it trains on and reaches ``total_frames``; the environment
    frames it took (more: the episodes in flight at the start of each batch) are ``env_frames``.

    A batch is released once enough episodes have finished to fill it, so most of its steps were
    collected one policy update before the loop trains on them. With a revision that trains unfinished
    steps at once (``EpisodicRewardRevision(..., unfinished="train")``) each collected batch is yielded
    as it was collected, revised, so every step is trained in the update after it was collected. Every step carries
    ``("collector", "policy_version")``, the number of batches yielded before it was collected:
    ``yielded - version`` is its age in updates when batch ``yielded`` trains it.

    Args:
        create_env_fn, policy: as :class:`torchrl.collectors.Collector`.

    Keyword Args:
        revision: a :class:`~torchrl_ere.ere.RewardRevision` (:class:`~torchrl_ere.ere.EpisodicRewardRevision`,
            :class:`~torchrl_ere.ere.NecsaRevision`, or a subclass of your own).
        frames_per_batch: steps per yielded batch.
        total_frames: frames to yield over the run (``-1``: endless).
        **kwargs: other :class:`~torchrl.collectors.Collector` arguments (``split_trajs`` and
            ``postproc`` are refused: the revision needs the flat, unpadded batch).

    Examples:
        >>> import torch
        >>> from torchrl.envs import StepCounter, TransformedEnv
        >>> from torchrl_ere.ere import EpisodicMemory, EpisodicRewardRevision
        >>> from torchrl_ere.games import AdversaryEnv
        >>> env = TransformedEnv(AdversaryEnv("SumoAnts", lambda obs: torch.zeros(8), seed=0), StepCounter(20))
        >>> revision = EpisodicRewardRevision(EpisodicMemory(obs_dim=137, hidden=8, mlp=8), k=3)
        >>> collector = RevisedCollector(env, revision=revision, frames_per_batch=50, total_frames=100,
        ...                              auto_register_policy_transforms=False)
        >>> [batch.batch_size for batch in collector], len(collector), collector.env_frames
        ([torch.Size([50]), torch.Size([50])], 2, 100)
    """

    def __init__(self, create_env_fn, policy=None, *, revision, frames_per_batch: int, total_frames: int = -1,
                 **kwargs):
        if not isinstance(revision, RewardRevision):
            raise TypeError(f"revision must be a RewardRevision (EpisodicRewardRevision, NecsaRevision), got "
                            f"{type(revision).__name__}")
        for name in ("split_trajs", "postproc"):
            if kwargs.get(name):
                raise ValueError(f"RevisedCollector does not take {name}: the revision revises flat, unpadded "
                                 "batches itself")
        if int(frames_per_batch) != frames_per_batch or frames_per_batch < 1:
            raise ValueError(f"frames_per_batch must be a positive integer, got {frames_per_batch!r}")
        if total_frames != -1 and (int(total_frames) != total_frames or total_frames < 1):
            raise ValueError(f"total_frames must be -1 (endless) or a positive integer, got {total_frames!r}")
        # The inner collection runs until this collector has yielded its batches.
        super().__init__(create_env_fn, policy, frames_per_batch=frames_per_batch, total_frames=-1, **kwargs)
        self.revision = revision
        self.revised_frames_per_batch = int(frames_per_batch)
        self.num_batches = None if total_frames == -1 else -(-int(total_frames) // int(frames_per_batch))
        self.env_frames = 0
        self._queue: TensorDictBase | None = None

    def __len__(self) -> int:
        if self.num_batches is None:
            raise RuntimeError("an endless RevisedCollector (total_frames=-1) has no length")
        return self.num_batches

    def iterator(self) -> Iterator[TensorDictBase]:
        yielded = 0
        if self.num_batches == 0:
            return
        for batch in super().iterator():
            self.env_frames += batch.numel()
            stamp_policy_version(batch, yielded)  # one policy update per yielded batch
            for out in self._ready(self.revision.revise(batch)):
                yielded += 1
                yield out
                if yielded == self.num_batches:
                    return

    def _ready(self, revised: TensorDictBase) -> Iterator[TensorDictBase]:
        """The batches ``revised`` completes: itself when the revision holds nothing back for training
        (``unfinished="train"``: the collected batch, its ``[B, T]`` layout kept for GAE), else every full
        ``frames_per_batch`` of the queue of finished episodes."""
        if self.revision.unfinished == "train":
            yield revised
            return
        size = self.revised_frames_per_batch
        self._queue = revised if self._queue is None else torch.cat([self._queue, revised])
        while self._queue.shape[0] >= size:
            out, self._queue = self._queue[:size].clone(), self._queue[size:]
            yield out
