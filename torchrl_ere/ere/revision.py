"""The reward revision of Algorithm 1 as TorchRL transforms on collected batches, and the memory's contract.

:class:`RewardRevision` is what every revision shares: it checks a batch, assembles whole finished
episodes out of it (:class:`~torchrl_ere.ere.episodes.EpisodeAssembler`), indexes their k-step
patterns, writes the outputs and keeps the state. A subclass says how rewards change (``_feedback``):
:class:`EpisodicRewardRevision` is ERE's (fit the memory, score, group mean, Eq. 3-5);
:class:`~torchrl_ere.ere.necsa.NecsaRevision` is NECSA's. The memory is anything that implements
:class:`PatternMemory`.
"""

from __future__ import annotations

import math
import warnings
from typing import Callable, NamedTuple, Protocol, Sequence, runtime_checkable

import torch
from tensordict import TensorDictBase
from tensordict.utils import NestedKey, unravel_key
from torch import Tensor, nn
from torchrl.envs.transforms import Transform

from torchrl_ere.ere.episodes import EpisodeAssembler
from torchrl_ere.ere.feedback import MODES, OUTCOME_CONDITIONED, GroupMean, check_group_size, conditional_revision
from torchrl_ere.ere.memory import to_memory
from torchrl_ere.ere.patterns import PatternIndex, check_pattern_args, pattern_index

REVISION_MODES = (*MODES, "necsa", "outcome_shaping")
SCORING = ("after_fit", "before_fit")
"""When ERE scores a batch's patterns: ``after_fit``, with the memory just fitted on that batch (Algorithm 1,
the method: a score is partly the pattern's own episode return, learnt in-sample); ``before_fit``, with the
memory as earlier batches left it (held-out scores: a control that says how much of ERE's signal is
in-sample). The fit happens either way."""
UNFINISHED = ("hold", "train")
"""What happens to the steps of episodes still running at the end of a batch: ``hold`` them until their
episode finishes, then train them revised (the method); or ``train`` them now with the env reward."""
ERE_KEYS = (("ere", "h_score"), ("ere", "delta"), ("ere", "revised"))
#: Finished episodes after which a run whose every outcome was a tie is warned about (once).
TIE_WARNING_EPISODES = 100
_ENV_ERR = (
    "{name} revises whole collected batches of finished episodes, it is not a per-step environment transform: "
    "use it as Collector(postproc=...), as a replay-buffer transform (it works on extend), or call "
    "revision(batch) / revision.revise(batch) before GAE."
)


def check_revision_args(*, k: int = 3, group_size: int | None = 100, eps: float = 0.1, mode: str | None = "two_case",
                        pad: str | None = None, unfinished: str = "hold", scoring: str = "after_fit") -> None:
    """Validate a revision's arguments: the one check, run where a value enters (the config when it is read,
    a constructor when it is called); ``group_size=None``: a revision without groups (NECSA); ``mode=None``:
    the config's ``none``, checked by the config."""
    check_pattern_args(k, pad)
    if mode is not None and mode not in REVISION_MODES:
        raise ValueError(f"unknown revision mode {mode!r}; valid: {', '.join(REVISION_MODES)}")
    if unfinished not in UNFINISHED:
        raise ValueError(f"unknown revision unfinished={unfinished!r}; valid: {', '.join(UNFINISHED)}")
    if scoring not in SCORING:
        raise ValueError(f"unknown revision scoring={scoring!r}; valid: {', '.join(SCORING)}")
    if group_size is not None:
        check_group_size(group_size)
    if not isinstance(eps, (int, float)) or not math.isfinite(eps) or eps < 0:
        raise ValueError(f"revision coefficient eps must be a finite number >= 0, got {eps!r}")


def has_steps(data: TensorDictBase) -> bool:
    """Whether a revised batch holds a step to train on. It holds none while every episode is still running
    (``unfinished="hold"``): skip GAE and the update then. ``data.numel()`` cannot tell, tensordict bounds it
    below by 1."""
    return data.batch_size.numel() > 0


@runtime_checkable
class PatternMemory(Protocol):
    """What :class:`EpisodicRewardRevision` needs of its episodic memory M (also an ``nn.Module``, so that it
    is checkpointed and moved with the revision). Bring your own - another network, a kNN table - by
    implementing these two methods; the revision accepts it by this type.

    Patterns come as rows of a state table, so that each state is stored once: ``states [S, D]`` (in the
    memory's dtype, on the device of its first parameter or buffer) and ``index [P, k]``, pattern i being
    ``states[index[i]]``.

    * ``fit(states, index, targets)``: learn from one batch's finished episodes, ``targets [P]`` (float64)
      being each pattern's episode return R_e. Called once per batch, before scoring (Algorithm 1). Returns
      the loss to log as ``ere/memory_loss``, or ``None``.
    * ``score_indexed(states, index)``: the scores h(p) ``[P]`` (finite) of the patterns.
    """

    def fit(self, states: Tensor, index: Tensor, targets: Tensor) -> float | None: ...

    def score_indexed(self, states: Tensor, index: Tensor) -> Tensor: ...


class FixedScore(nn.Module):
    """A :class:`PatternMemory` that never learns: h(p) = ``score(p)`` for a fixed function of the patterns
    ``[P, k, D] -> [P]`` (a module or a function; or subclass and define ``forward``). For hand-made scores
    and tests.

    Examples:
        >>> memory = FixedScore(lambda patterns: patterns.sum((1, 2)))
        >>> memory.score_indexed(torch.arange(4.0).unsqueeze(-1), torch.tensor([[0, 1], [2, 3]])).tolist()
        [1.0, 5.0]
    """

    def __init__(self, score: Callable[[Tensor], Tensor] | None = None):
        super().__init__()
        self.score = score

    def forward(self, patterns: Tensor) -> Tensor:
        if self.score is None:
            raise NotImplementedError("FixedScore needs a score function, or a subclass defining forward")
        return self.score(patterns)

    def fit(self, states: Tensor, index: Tensor, targets: Tensor) -> None:
        return None

    def score_indexed(self, states: Tensor, index: Tensor) -> Tensor:
        return self(states[index])


class FinishedPatterns(NamedTuple):
    """The episodes that finish within a batch, as a revision sees them: their patterns, returns R_e [E]
    (float64) and outcomes [E] (+1 win, -1 loss, 0 tie)."""

    patterns: PatternIndex
    returns: Tensor
    outcome: Tensor


class RewardRevision(Transform):
    """What every reward revision shares: checks, episode assembly, patterns, outputs, state.

    Every entry point behaves the same: :meth:`revise` (also ``revision(batch)`` and a collector's
    ``postproc``, which call it) revises a collected batch; data that already carries ``("ere", "revised")``
    passes through untouched, so that sampling from a buffer never revises again. As a replay-buffer
    transform (``extend``) it stores the revised batch, or nothing when no step is left to train.

    Subclasses implement :meth:`_feedback` (how the rewards of a batch's finished episodes change),
    :attr:`coefficient`, and the class attribute ``modes``; see :class:`EpisodicRewardRevision` for the
    outputs and arguments.
    """

    modes: tuple[str, ...] = ()
    """The revision modes the class implements."""

    def __init__(self, memory: nn.Module, *, k: int, eps: float, mode: str, group_size: int | None = None,
                 reward_key: NestedKey = ("next", "reward"), outcome_key: NestedKey = ("next", "outcome"),
                 done_key: NestedKey = ("next", "done"), traj_key: NestedKey = ("collector", "traj_ids"),
                 mask_key: NestedKey = ("collector", "mask"), observation_key: NestedKey = "observation",
                 next_observation_key: NestedKey | None = None, pad: str | None = None, unfinished: str = "hold",
                 extra_in_keys: Sequence[NestedKey] = ()):
        name = type(self).__name__
        if not isinstance(memory, nn.Module):
            raise TypeError(f"{name}: memory must be an nn.Module, got {type(memory).__name__}")
        check_revision_args(k=k, group_size=group_size, eps=eps, mode=mode, pad=pad, unfinished=unfinished)
        if mode not in self.modes:
            raise ValueError(f"{name} does not implement mode {mode!r} (valid: {', '.join(self.modes)}); "
                             "mode 'necsa' is NecsaRevision(NecsaMemory(...)), mode 'outcome_shaping' OutcomeShaping(eps)")
        reward_key, observation_key = unravel_key(reward_key), unravel_key(observation_key)
        if next_observation_key is None:
            obs = observation_key if isinstance(observation_key, tuple) else (observation_key,)
            next_observation_key = ("next", *obs)
        leaf = reward_key[-1] if isinstance(reward_key, tuple) else reward_key
        prefix = reward_key[:-1] if isinstance(reward_key, tuple) else ()
        reward_env_key = unravel_key((*prefix, leaf + "_env"))
        in_keys = [observation_key, next_observation_key, reward_key, outcome_key, done_key, traj_key,
                   *map(unravel_key, extra_in_keys)]
        super().__init__(in_keys=in_keys, out_keys=[reward_key, reward_env_key, *ERE_KEYS])
        (self.observation_key, self.next_observation_key, self.reward_key, self.outcome_key, self.done_key,
         self.traj_key) = self.in_keys[:6]
        self.reward_env_key = reward_env_key
        self.assembler = EpisodeAssembler(traj_key=traj_key, done_key=done_key, mask_key=mask_key)
        self.memory = memory
        self.k, self.eps, self.mode, self.pad, self.unfinished = k, float(eps), mode, pad, unfinished
        self._stats: dict[str, float] = {}
        self._finished = self._decisive = 0  # episodes seen, and those won or lost (the tie warning)
        self._register_load_state_dict_pre_hook(_renamed_assembler)

    # ------------------------------------------------------------------ where it runs
    def revise(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Revise one collected batch (already revised data passes through); see the class for what comes out."""
        if ("ere", "revised") in tensordict.keys(include_nested=True):
            return tensordict
        return self._revise(tensordict)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """``revision(batch)``, a collector's ``postproc``, a buffer's sample: :meth:`revise`."""
        return self.revise(tensordict)

    def _inv_call(self, tensordict: TensorDictBase) -> TensorDictBase | None:
        """Replay-buffer ``extend``: :meth:`revise`, storing nothing when no step is left to train."""
        out = self.revise(tensordict)
        return out if has_steps(out) else None

    def _call(self, next_tensordict):
        raise RuntimeError(_ENV_ERR.format(name=type(self).__name__))

    def _step(self, tensordict, next_tensordict):
        raise RuntimeError(_ENV_ERR.format(name=type(self).__name__))

    def _reset(self, tensordict, tensordict_reset):
        raise RuntimeError(_ENV_ERR.format(name=type(self).__name__))

    def transform_output_spec(self, output_spec):
        raise RuntimeError(_ENV_ERR.format(name=type(self).__name__))

    # ------------------------------------------------------------------ batch -> finished episodes
    def check(self, td: TensorDictBase) -> None:
        """Raise on a batch this revision cannot read: missing keys, wrong shapes, non-finite values, outcomes
        outside {-1, 0, 1}, a padded layout."""
        name = type(self).__name__
        if not isinstance(td, TensorDictBase):
            raise TypeError(f"{name} expects a TensorDict, got {type(td).__name__}")
        if td.batch_dims < 1:
            raise ValueError(f"expected a batch of steps ([N] or [B, T]), got batch_size {tuple(td.batch_size)}")
        keys = set(td.keys(include_nested=True, leaves_only=True))
        missing = [key for key in self.in_keys if key not in keys]
        if missing:
            raise KeyError(f"{name}: missing key(s) {missing} in the batch (keys: {sorted(map(str, keys))})")
        self.assembler.check(td)
        batch = tuple(td.batch_size)
        for key in (self.reward_key, self.outcome_key, self.done_key, self.traj_key):
            shape = tuple(td.get(key).shape)
            if shape not in (batch, batch + (1,)):
                raise ValueError(f"{key} must have shape {batch + (1,)} (one value per step), got {shape}")
        for key in (self.observation_key, self.next_observation_key):
            value = td.get(key)
            if value.ndim != td.batch_dims + 1:
                raise ValueError(f"{key} must be one vector per step, {batch + ('D',)}, got {tuple(value.shape)}")
            if value.is_floating_point() and not torch.isfinite(value).all():
                raise ValueError(f"non-finite values (nan/inf) in {key}")
        if not torch.isfinite(td.get(self.reward_key)).all():
            raise ValueError(f"non-finite rewards (nan/inf) in {self.reward_key}")
        outcome = td.get(self.outcome_key)
        if outcome.is_floating_point() and not (outcome == outcome.round()).all():
            raise ValueError(f"outcome {self.outcome_key} must be integer-valued in {{-1, 0, 1}}")
        bad = ~((outcome == -1) | (outcome == 0) | (outcome == 1))
        if bad.any():
            raise ValueError(
                f"outcome {self.outcome_key} must be in {{-1, 0, 1}} (loss, tie, win), got "
                f"{sorted(set(outcome[bad].tolist()))[:5]}"
            )

    def finished_patterns(self, batch: TensorDictBase) -> FinishedPatterns:
        """The patterns, returns and outcomes of the episodes that finish within ``batch`` (unfinished ones are
        dropped), as the revision would see them; its own state (held fragments, memory, groups) is untouched.
        For measuring a memory on fresh episodes (:func:`~torchrl_ere.ere.diagnostics.memory_accuracy`)."""
        self.check(batch)
        held = self.assembler
        assembler = EpisodeAssembler(traj_key=held.traj_key, done_key=held.done_key, mask_key=held.mask_key)
        episodes, _, _ = assembler.split_rows(batch)
        if episodes.shape[0] == 0:
            raise ValueError("no episode finishes in the batch; collect longer")
        return self._patterns_of(episodes)

    def _patterns_of(self, episodes: TensorDictBase) -> FinishedPatterns:
        """Patterns, returns R_e (the undiscounted sum of the env reward, float64) and outcomes (read at each
        episode's last step) of flat finished ``episodes``."""
        end = episodes.get(self.done_key).reshape(-1).to(torch.bool)
        idx = self._pattern_index(episodes, end)
        layout = idx.layout
        returns = torch.zeros(layout.length.shape[0], dtype=torch.float64, device=layout.length.device)
        returns.index_add_(0, layout.episode, episodes.get(self.reward_key).reshape(-1).to(torch.float64))
        return FinishedPatterns(idx, returns, episodes.get(self.outcome_key).reshape(-1)[layout.end].long())

    def _pattern_index(self, episodes: TensorDictBase, end: Tensor) -> PatternIndex:
        """The k-step patterns of the finished episodes (over s_0..s_T, the final next-observation included)."""
        return pattern_index(episodes.get(self.observation_key), episodes.get(self.next_observation_key), end,
                             self.k, pad=self.pad)

    # ------------------------------------------------------------------ the revision
    def _revise(self, td: TensorDictBase) -> TensorDictBase:
        self.check(td)
        episodes, held, rows = self.assembler.split_rows(td)
        held_steps = 0 if held is None else held.shape[0]
        reward_env = episodes.get(self.reward_key)
        if episodes.shape[0] == 0:
            out = episodes.clone(False)
            out.set(self.reward_env_key, reward_env)
            for key in ERE_KEYS:
                out.set(key, torch.zeros_like(reward_env, dtype=torch.bool if key[-1] == "revised" else None))
            self._stats = {"ere/episodes": 0.0, "ere/held_steps": float(held_steps)}
            self.assembler.hold(held)
            if self.unfinished == "hold":
                return out
            self._stats["ere/trained_revised_frac"] = 0.0
            return self._as_batch(td, out, rows)

        idx, returns, outcome = self._patterns_of(episodes)
        layout = idx.layout
        self._check_outcomes(outcome)
        revised, h_step, delta_step, mask, has_pattern, stats = self._feedback(idx, returns, outcome,
                                                                               reward_env.reshape(-1))
        h, delta = h_step[idx.step], delta_step[idx.step]
        shape, dtype = reward_env.shape, reward_env.dtype
        episodes.set(self.reward_env_key, reward_env)
        episodes.set(self.reward_key, revised.reshape(shape))
        episodes.set(("ere", "h_score"), h_step.to(dtype).reshape(shape))
        episodes.set(("ere", "delta"), delta_step.to(dtype).reshape(shape))
        episodes.set(("ere", "revised"), mask.reshape(shape))
        self._stats = {
            "ere/episodes": float(returns.numel()),
            "ere/held_steps": float(held_steps),
            **stats,
            "ere/revised_frac": mask.float().mean().item(),
            "ere/pattern_frac": has_pattern.float().mean().item(),
            "ere/h_mean": h.mean().item() if h.numel() else float("nan"),
            "ere/delta_mean": delta.mean().item() if delta.numel() else float("nan"),
            "ere/delta_abs_mean": delta.abs().mean().item() if delta.numel() else float("nan"),
            "ere/return_mean": returns.mean().item(),
            "ere/win_frac": (outcome == 1).double().mean().item(),
            "ere/loss_frac": (outcome == -1).double().mean().item(),
            **self._outcome_stats(outcome[layout.episode], delta_step, revised - reward_env.reshape(-1), mask),
        }
        self.assembler.hold(held)
        if self.unfinished == "hold":
            return episodes
        out = self._as_batch(td, episodes, rows)
        self._stats["ere/trained_revised_frac"] = out.get(("ere", "revised")).float().mean().item()
        return out

    def _feedback(self, idx: PatternIndex, returns: Tensor, outcome: Tensor, reward: Tensor):
        """How the rewards ``[N]`` of flat finished episodes change. Returns ``(revised reward, h, delta, revised
        mask, has pattern, stats)``, the first five per step ``[N]``."""
        raise NotImplementedError

    @property
    def coefficient(self) -> float:
        """The factor on delta where a reward is revised."""
        raise NotImplementedError

    @property
    def warns_on_ties(self) -> bool:
        """Whether a run of only tied episodes revises nothing (and so is warned about)."""
        return False

    def _as_batch(self, td: TensorDictBase, episodes: TensorDictBase, rows: Tensor) -> TensorDictBase:
        """``unfinished="train"``: the batch ``td`` as collected, with the revision's entries of its steps
        that belong to the finished ``episodes`` (``rows``: their places in ``td``, -1 for held steps,
        already trained); every other step keeps its env reward, with h = delta = 0, unrevised."""
        out = td.clone(False)
        reward_env = td.get(self.reward_key)
        out.set(self.reward_env_key, reward_env)
        here = rows >= 0
        for key in (self.reward_key, *ERE_KEYS):
            source = episodes.get(key)
            value = reward_env.clone() if key == self.reward_key else torch.zeros(
                reward_env.shape, dtype=source.dtype, device=reward_env.device)
            value.view(-1, *source.shape[1:])[rows[here]] = source[here]
            out.set(key, value)
        return out

    def _check_outcomes(self, outcome: Tensor) -> None:
        """Warn once if the first :data:`TIE_WARNING_EPISODES` finished episodes were all ties: an
        outcome-conditioned revision then revises nothing, which usually means the env reports no outcome
        (a reader that fills a missing one with 0)."""
        if self._decisive or self._finished >= TIE_WARNING_EPISODES or not self.warns_on_ties:
            return  # decided, or already warned (the threshold is crossed once)
        self._finished += outcome.numel()
        self._decisive += int((outcome != 0).sum())
        if not self._decisive and self._finished >= TIE_WARNING_EPISODES:
            warnings.warn(
                f"{type(self).__name__}: all {self._finished} finished episodes so far ended as ties "
                f"({self.outcome_key} == 0 at their last step), and mode {self.mode!r} revises only won and "
                "lost episodes, so no reward has been revised: does the env report +1 win / -1 loss at "
                f"{self.outcome_key}?", RuntimeWarning, stacklevel=4)

    def _outcome_stats(self, outcome: Tensor, delta: Tensor, change: Tensor, mask: Tensor) -> dict[str, float]:
        """Per-outcome aggregates of the revision (the sign check of Eq. 3 on real batches).

        For won / lost / tied episodes: their steps, their revised steps, and over the revised steps the
        extremes of delta and of the reward change (revised - env reward); ``ere/eps_residual_max`` is
        max |change - coefficient*delta| over all revised steps, ``ere/unrevised_change_absmax`` max |change|
        over the others (0). nan where there is no such step.
        """
        change = change.to(torch.float64)
        out: dict[str, float] = {}
        for name, value in (("win", 1), ("loss", -1), ("tie", 0)):
            steps = outcome == value
            rev = steps & mask
            out[f"ere/{name}_steps"] = float(steps.sum().item())
            out[f"ere/{name}_revised_steps"] = float(rev.sum().item())
            if name == "tie":
                continue
            d, c = delta[rev], change[rev]
            some = d.numel() > 0
            out[f"ere/{name}_delta_min"] = d.min().item() if some else math.nan
            out[f"ere/{name}_delta_max"] = d.max().item() if some else math.nan
            out[f"ere/{name}_change_min"] = c.min().item() if some else math.nan
            out[f"ere/{name}_change_max"] = c.max().item() if some else math.nan
        residual = (change - self.coefficient * delta)[mask]
        out["ere/eps_residual_max"] = residual.abs().max().item() if residual.numel() else math.nan
        untouched = change[~mask]
        out["ere/unrevised_change_absmax"] = untouched.abs().max().item() if untouched.numel() else math.nan
        return out

    # ------------------------------------------------------------------ state and logging
    def diagnostics(self) -> dict[str, float]:
        """Metrics of the last revised batch, under ``ere/`` (memory loss, share revised, ...)."""
        return dict(self._stats)

    @property
    def held_steps(self) -> int:
        """Steps of unfinished episodes waiting for a later batch."""
        return self.assembler.held_steps

    def drop_held(self) -> int:
        """Forget the unfinished fragments (see :meth:`EpisodeAssembler.drop_held`)."""
        return self.assembler.drop_held()

    def resumable_state_dict(self) -> dict:
        """``state_dict()`` without the held fragments of unfinished episodes: what a resumed run can use.
        A new collector numbers trajectories afresh, so those fragments could never finish (and they are
        most of the state: 26 of 36 MB for 128 SumoHumans games)."""
        state = self.state_dict()
        state["assembler._extra_state"] = {"held": None}
        return state

    def __deepcopy__(self, memo):
        raise TypeError(
            f"{type(self).__name__} is not deep-copied: it learns in place (memory, group means, held episodes), "
            "so a copy would learn apart from the object you keep and checkpoint. MultiAsyncCollector(postproc=...) "
            "copies its postproc: use Collector or MultiSyncCollector(postproc=revision), or call revision(batch) in "
            "the loop; to clone a revision, load its state_dict() into a new one")


def _renamed_assembler(state_dict, prefix, *args) -> None:
    """Load state dicts written before the assembler's attribute was named ``assembler`` (``episodes.*``)."""
    old = f"{prefix}episodes."
    for key in [key for key in state_dict if key.startswith(old)]:
        state_dict[f"{prefix}assembler.{key[len(old):]}"] = state_dict.pop(key)


class EpisodicRewardRevision(RewardRevision):
    """Revise the rewards of finished episodes with the episodic memory (Algorithm 1, Eq. 3-5).

    For every episode that finishes in a batch, in finishing order: extract its k-step patterns, fit
    the memory on (patterns, R_e) (R_e = undiscounted sum of the environment reward), predict
    h = M(p) with the updated memory (``scoring="before_fit"``: with the memory before this fit), compute the
    group mean Rbar (Eq. 4) and the feedback
    delta = h - Rbar (Eq. 5), and revise the reward of each pattern's initial step (Eq. 3, ``mode``).
    All finished episodes of a batch are processed together; the group bookkeeping stays exact per
    episode, and the memory's ``fit`` takes its minibatch Adam steps over all their patterns (the
    batched form of Algorithm 3).

    A batch may be flat ``[N]`` (one env, or concatenated episodes) or ``[B, T]`` (a batched env,
    time last). The :class:`~torchrl_ere.ere.episodes.EpisodeAssembler` (``self.assembler``) holds
    unfinished fragments back and completes them with later batches, so every episode is revised
    exactly once, whole; see it for the finishing order.

    What comes out depends on ``unfinished``:

    * ``"hold"`` (the method): a flat TensorDict of the batch's finished episodes, whole (held steps of
      earlier batches included), one after another in finishing order. Every step is trained once,
      revised, but a held step is trained one or more policy updates after it was collected.
    * ``"train"``: the batch itself, its shape and order kept. Steps of episodes that finished in it
      carry revised rewards (the revision still sees each episode whole); steps of episodes still
      running carry the env reward, and their episode's later steps are revised when it finishes. Every
      step is trained once, in the update after it was collected, as in plain PPO, and a fixed-size
      batch stays fixed-size (``Collector(postproc=revision)`` in any PPO script).

    Both add: the revised reward at ``reward_key``, the environment reward at
    ``reward_key[:-1] + (reward_key[-1] + "_env",)`` (``("next", "reward_env")``), and per-step
    ``("ere", "h_score")``, ``("ere", "delta")`` (0 where no pattern starts or the episode is still
    running) and ``("ere", "revised")`` (bool), shaped like the reward. Where it runs:
    :class:`RewardRevision`; place it before GAE and extend a buffer once per batch.

    Args:
        memory: a :class:`PatternMemory` nn.Module, typically :class:`~torchrl_ere.ere.EpisodicMemory`
            (:class:`FixedScore` wraps a fixed scoring function).
        k: pattern length (>= 1).
        group_size: n, episodes per group (>= 1).
        eps: revision coefficient epsilon (>= 0).
        mode: ``"two_case"`` (the method), ``"all_case"``, ``"historical_score"`` or ``"memory_only"``
            (the memory learns and scores, no reward changes).
        scoring: ``"after_fit"`` (the method) or ``"before_fit"`` (held-out scores, a control); see
            :data:`SCORING`.

    Keyword Args:
        reward_key, outcome_key, done_key, traj_key: where to read the env reward ([..., 1]),
            the outcome (+1 win, -1 loss, 0 tie, read at each episode's last step), the done flag and
            the trajectory id. A batch carrying ``mask_key`` (padded layouts) is refused.
        observation_key: state s_t; the episode's final state s_T is read from
            ``next_observation_key`` (default ``("next", *observation_key)``) at its last step.
        pad: ``None`` or ``"edge"`` (repeat s_T so every step gets a pattern).
        unfinished: ``"hold"`` or ``"train"`` (above).

    Examples:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_ere.ere import EpisodicMemory, EpisodicRewardRevision
        >>> revision = EpisodicRewardRevision(EpisodicMemory(obs_dim=2, hidden=8, mlp=8), k=3)
        >>> last = torch.arange(6).eq(5).unsqueeze(-1)              # one 6-step episode, a win
        >>> batch = TensorDict({
        ...     "observation": torch.randn(6, 2),
        ...     "collector": {"traj_ids": torch.zeros(6, dtype=torch.long)},
        ...     "next": {"observation": torch.randn(6, 2), "reward": torch.ones(6, 1),
        ...              "done": last, "outcome": last.long()},
        ... }, batch_size=[6])
        >>> out = revision(batch)
        >>> out["next", "reward_env"].sum().item(), out["ere", "revised"].shape
        (6.0, torch.Size([6, 1]))
        >>> revision(batch[:3]).batch_size                         # unfinished: held back
        torch.Size([0])
        >>> revision(batch[3:]).batch_size                         # finished by the next batch
        torch.Size([6])
    """

    modes = MODES

    def __init__(self, memory: PatternMemory, k: int = 3, group_size: int = 100, eps: float = 0.1,
                 mode: str = "two_case", scoring: str = "after_fit", **keys):
        if not (isinstance(memory, nn.Module) and isinstance(memory, PatternMemory)):
            raise TypeError(f"EpisodicRewardRevision: memory must be an nn.Module implementing PatternMemory "
                            f"(fit(states, index, targets) and score_indexed(states, index)), got {type(memory).__name__}; "
                            "a fixed scoring module is FixedScore(module)")
        check_revision_args(scoring=scoring)
        super().__init__(memory, k=k, eps=eps, mode=mode, group_size=group_size, **keys)
        self.group = GroupMean(group_size)
        self.scoring = scoring

    @property
    def coefficient(self) -> float:
        return self.eps

    @property
    def warns_on_ties(self) -> bool:
        return self.mode in OUTCOME_CONDITIONED

    def _feedback(self, idx: PatternIndex, returns: Tensor, outcome: Tensor, reward: Tensor):
        """Fit M and predict h (in the order ``scoring`` says), group mean and delta (Eq. 4-5), revise (Eq. 3)."""
        layout, step = idx.layout, idx.step
        n, device = reward.shape[0], reward.device
        targets = returns[layout.episode[step]]
        if self.scoring == "before_fit":
            h = self.score(idx.states, idx.index).to(device)
        loss = self.memory.fit(idx.states, idx.index, targets) if step.numel() else None
        if self.scoring == "after_fit":
            h = self.score(idx.states, idx.index).to(device)
        group_mean = self.group(returns)
        delta = h.to(torch.float64) - group_mean[layout.episode[step]]
        h_step = torch.zeros(n, dtype=torch.float64, device=device)
        delta_step = torch.zeros(n, dtype=torch.float64, device=device)
        has_pattern = torch.zeros(n, dtype=torch.bool, device=device)
        h_step[step], delta_step[step], has_pattern[step] = h.to(torch.float64), delta, True
        revised, mask = conditional_revision(reward, h_step, delta_step, outcome[layout.episode], has_pattern,
                                             eps=self.eps, mode=self.mode)
        return revised, h_step, delta_step, mask, has_pattern, {
            "ere/memory_loss": float("nan") if loss is None else loss, "ere/group_mean": group_mean[-1].item()}

    @torch.no_grad()
    def score(self, states: Tensor, index: Tensor, memory: PatternMemory | None = None) -> Tensor:
        """h = M(p) ``[P]`` for the patterns ``states[index]``, with ``memory`` (default: the revision's), checked."""
        if index.shape[0] == 0:
            return states.new_zeros(0)
        memory = self.memory if memory is None else memory
        states, index = to_memory(memory, states, index)
        h = memory.score_indexed(states, index)
        if h.shape not in ((index.shape[0],), (index.shape[0], 1)):
            raise ValueError(f"memory must map patterns [P, k, D] to scores [P], got shape {tuple(h.shape)}")
        h = h.reshape(-1)
        if not torch.isfinite(h).all():
            raise ValueError("memory returned non-finite scores")
        return h

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(k={self.k}, group_size={self.group.group_size}, eps={self.eps}, "
            f"mode={self.mode!r}, scoring={self.scoring!r}, unfinished={self.unfinished!r}, "
            f"held_steps={self.held_steps})"
        )
