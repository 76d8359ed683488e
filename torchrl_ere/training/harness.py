"""The run's harness: what every run does around its PPO iterations, training an adversary and retraining a victim alike.

A loop (:mod:`torchrl_ere.training.loop`, :mod:`torchrl_ere.defense.loop`) builds its learner, then
hands a :class:`RunLoop` what it checkpoints and reads one PPO iteration per batch::

    loop = RunLoop(cfg, run_dir, name, state, logger)
    loop.resume()                                   # resume=true: the checkpoint's counters and state
    if loop.nothing_left():
        return loop.result()
    with loop.collecting(collector):                # stop signals; the collector shut down however it ends
        for batch in loop.batches(collector):       # counted; experiment.stop_after or a signal ends it
            ...                                     # collect -> ... -> loss -> weights, loop.lap("phase")
            loop.end_iteration(metrics, win=...)    # metrics.jsonl, checkpoint cadence, progress bar
    loop.finish(summary, so_far)                    # the last line of train.log

The loop owns the counters (frames, iterations, the rolling window of outcomes), the random
generators' state, the metric rows and their ``time/*`` entries, the checkpoint cadence
(``experiment.checkpoint_every`` iterations or ``experiment.checkpoint_minutes``, the last iteration, a
stop), the stop signals (:data:`STOP_SIGNALS`) and the summary lines (:func:`say`). The shared steps of
an iteration are here too: :func:`finished_episodes` and :func:`ppo_update`.

A stop signal (Slurm's pre-emption or time limit, ``kill``, Ctrl-C) lets the iteration under way finish,
checkpoints it, says one line (the frames reached, the resume command) and exits with 128 + the
signal's number (:class:`Interrupted`); a second one exits at once, the last checkpoint whole. A
handler installed before (submitit's requeue in a submitit job) is called after the checkpoint.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import random
import shlex
import signal
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any, Iterator, Protocol

import numpy as np
import torch
from tensordict import TensorDictBase
from torchrl.modules import set_recurrent_mode
from tqdm.auto import tqdm

from torchrl_ere.cli import OutputError, check_writable
from torchrl_ere.training.builders import make_buffer
from torchrl_ere.training.checkpoint import CHECKPOINT_NAME, load_checkpoint, rng_state, save_checkpoint, set_rng_state
from torchrl_ere.training.config import RunConfig
from torchrl_ere.training.metrics import MetricSink, outcome_rates

SUMMARY_LOG = "train.log"
METRICS_NAME = "metrics.jsonl"
_summary = logging.getLogger("torchrl_ere.run")
_summary.propagate = False  # printed here; Hydra's console handler would print it twice
#: Signals that stop a run at the end of the iteration under way: Slurm's (SIGTERM before a kill, or
#: ``--signal``'s choice), submitit's pre-emption and time-limit signal (SIGUSR2), ``kill``, Ctrl-C.
STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT, signal.SIGUSR1, signal.SIGUSR2)

#: The stop signals a worker process (a ``ParallelEnv``'s, a collector's) ignores: a terminal's Ctrl-C and
#: Slurm's ``--signal`` reach every process of the group or job step, and the training process stops its
#: workers itself. SIGTERM keeps its default: it is how a worker that will not close is ended.
WORKER_IGNORED = (signal.SIGINT, signal.SIGUSR1, signal.SIGUSR2)


class Interrupted(SystemExit):
    """A run stopped by a stop signal: exits with ``128 + signum`` (SIGTERM 143, SIGINT 130, SIGUSR1 138,
    SIGUSR2 140), the shell's convention for a process ended by that signal; ``line`` says what was kept."""

    def __init__(self, signum: int, line: str):
        super().__init__(128 + signum)
        self.signum, self.line = signum, line


def say(message: str) -> None:
    """Print one of the run's summary lines and append it to ``<run dir>/train.log``."""
    print(message, flush=True)
    _summary.info(message)


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


@contextlib.contextmanager
def run_logging(run_dir: str | Path, threads: int):
    """Within: ``threads`` torch threads, :func:`say` lines appended to ``<run_dir>/train.log`` and TorchRL's
    own logger at warnings (one "Initialized storage" line per batch otherwise). An unwritable run folder
    is refused first (:class:`~torchrl_ere.cli.OutputError`), before any work."""
    check_writable(run_dir, "run folder")
    previous = torch.get_num_threads()
    torch.set_num_threads(threads)
    logging.getLogger("torchrl").setLevel(logging.WARNING)
    Path(run_dir).mkdir(parents=True, exist_ok=True)
    handler = logging.FileHandler(Path(run_dir) / SUMMARY_LOG)  # appends
    handler.setFormatter(logging.Formatter("[%(asctime)s] %(message)s"))
    _summary.addHandler(handler)
    _summary.setLevel(logging.INFO)
    try:
        yield
    finally:
        torch.set_num_threads(previous)  # closing a batched env also changes it
        _summary.removeHandler(handler)
        handler.close()


@contextlib.contextmanager
def workers_ignore_stop_signals() -> Iterator[None]:
    """Within: :data:`WORKER_IGNORED` ignored, so the worker processes started here (spawned: an ignored
    signal stays ignored across ``exec``, and Python then leaves SIGINT alone) ignore them for good."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {signum: signal.signal(signum, signal.SIG_IGN) for signum in WORKER_IGNORED}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def collected(collector, threads: int):
    """The collector's batches, collected on one torch thread, with ``threads`` torch threads in between
    (revision, advantages, PPO). The policy's and victim's small ops gain nothing from more threads, and
    torch's OpenMP workers keep spinning after each op on the cores the physics threads need."""
    batches = iter(collector)
    while True:
        torch.set_num_threads(1)
        batch = next(batches, None)
        torch.set_num_threads(threads)
        if batch is None:
            return
        yield batch


def finished_episodes(batch: TensorDictBase, **extra: str) -> dict[str, torch.Tensor]:
    """Outcome, length and env return of every episode that ended in a collected batch, plus the ``extra``
    entries of ``batch["next"]`` (name -> key) at those steps."""
    done = batch["next", "done"].squeeze(-1)
    episodes = {"outcome": batch["next", "outcome"].squeeze(-1)[done]}
    episodes.update({name: batch["next", key].squeeze(-1)[done] for name, key in extra.items()})
    return {**episodes, "length": batch["next", "step_count"].squeeze(-1)[done].float(),
            "reward": batch["next", "episode_reward"].squeeze(-1)[done]}


def episode_metrics(episodes: dict[str, torch.Tensor]) -> dict[str, float]:
    """How many episodes finished in the batch, their mean length and env return (nan when none did)."""
    n = len(episodes["outcome"])
    return {"train/episodes": n,
            "train/episode_length": episodes["length"].mean().item() if n else math.nan,
            "train/episode_reward": episodes["reward"].mean().item() if n else math.nan}


def ppo_update(data: TensorDictBase, loss_module, optimizer, cfg: RunConfig, device, *,
               recurrent: bool = False) -> dict[str, float]:
    """Epochs x minibatches of the objective's loss (every ``loss_*`` term summed) on one batch (buffer
    extended once).

    ``recurrent``: ``data`` is ``[sequences, length]`` (:func:`torchrl_ere.defense.recurrent.sequences`),
    minibatches are whole sequences and the networks run in recurrent mode.
    """
    n = data.batch_size[0] if recurrent else data.batch_size.numel()
    minibatch = n // cfg.ppo.num_minibatches
    if minibatch == 0:
        return {}
    rows = data if recurrent else data.reshape(-1)
    buffer = make_buffer(n, minibatch, device)
    buffer.extend(rows)
    sums: dict[str, float] = {}
    for _ in range(cfg.ppo.epochs):
        for _ in range(cfg.ppo.num_minibatches):
            with set_recurrent_mode(True) if recurrent else contextlib.nullcontext():
                losses = loss_module(buffer.sample())
            total = sum(v for k, v in losses.items() if k.startswith("loss_"))
            optimizer.zero_grad()
            total.backward()
            grad_norm = torch.nn.utils.clip_grad_norm_(loss_module.parameters(), cfg.ppo.max_grad_norm)
            optimizer.step()
            for k, v in losses.items():
                if v.numel() == 1:
                    sums[f"loss/{k.removeprefix('loss_')}"] = sums.get(f"loss/{k.removeprefix('loss_')}", 0.0) + v.item()
            sums["loss/grad_norm"] = sums.get("loss/grad_norm", 0.0) + grad_norm.item()
    updates = cfg.ppo.epochs * cfg.ppo.num_minibatches
    return {k: v / updates for k, v in sums.items()}


class Checkpointed(Protocol):
    """A loop's own checkpointed state (networks, optimiser, normalisers): entries of the checkpoint."""

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: dict[str, Any]) -> None: ...


class RunLoop:
    """The frame of one run: counters, resume, batches, metric rows, checkpoints, stop, summary lines.

    Args:
        cfg: the run's root config (``experiment``: total frames, batch size, window, checkpoint cadence,
            ``stop_after``, progress bar, threads; ``resume`` and ``resume_from``; ``objective``'s rate schedule).
        run_dir: the run folder (``checkpoint.pt``, ``metrics.jsonl``, ``train.log``).
        name: the run's label at the start of its summary lines.
        state: what the loop checkpoints beside the counters, the config and the random generators.
        logger: a torchrl logger the metric rows also go to (None: ``metrics.jsonl`` only).
        command: the module that resumes the run (in the line a stop signal prints).
    """

    def __init__(self, cfg: RunConfig, run_dir: str | Path, name: str, state: Checkpointed, logger=None, *,
                 command: str = "torchrl_ere.train"):
        self.cfg, self.run_dir, self.name, self.state, self.command = cfg, Path(run_dir), name, state, command
        self.sink = MetricSink(logger, self.run_dir / METRICS_NAME)
        self.checkpoint_path = self.run_dir / CHECKPOINT_NAME
        batch_size = cfg.experiment.batch_size
        self.total_frames = math.ceil(cfg.experiment.total_frames / batch_size) * batch_size
        self.frames = self.iteration = 0
        self.window: deque = deque(maxlen=cfg.experiment.window)
        self.iterations_here, self.stopped = 0, False  # this process's (experiment.stop_after)
        self.batch_frames = 0
        self.times: dict[str, float] = {}
        self._started = self._lapped = 0.0
        self._bar = None
        self.checkpointed = 0  # the iteration the checkpoint on disk holds (0: none yet)
        self._checkpointed_at = time.monotonic()
        self.signum: int | None = None  # the stop signal received, if any, and when
        self._signalled = 0.0

    @property
    def remaining(self) -> int:
        return self.total_frames - self.frames

    @property
    def updates(self) -> int:
        """Policy updates before this iteration's: the version of the policy that collected its batch."""
        return self.iteration - 1

    @property
    def last(self) -> bool:
        """This iteration's batch reaches the total frame count."""
        return self.frames >= self.total_frames

    def state_dict(self) -> dict[str, Any]:
        return {"config": dataclasses.asdict(self.cfg), "frames": self.frames, "iteration": self.iteration,
                "window": list(self.window), **self.state.state_dict(), "rng": rng_state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.state.load_state_dict(state)
        self.frames, self.iteration = state["frames"], state["iteration"]
        self.window.extend(state["window"])
        set_rng_state(state["rng"])

    def resume(self) -> bool:
        """With ``resume=true``: load the checkpoint (``resume_from``, else this run's), drop the metric rows
        logged after it (a killed run repeats those iterations) and say so. False: a fresh run."""
        if not self.cfg.resume:
            return False
        source = Path(self.cfg.resume_from) if self.cfg.resume_from else self.checkpoint_path
        self.load_state_dict(load_checkpoint(source))
        self.checkpointed = self.iteration if source == self.checkpoint_path else 0
        with self._whole():
            dropped = self.sink.keep_until(self.iteration)
        say(f"[{self.name}] resuming from {source} at {self.frames} frames (iteration {self.iteration})"
            + (f"; dropped {dropped} metric rows logged after that checkpoint" if dropped else ""))
        return True

    def nothing_left(self) -> bool:
        """Whether the run already reached its total frame count (a resumed finished run); then says so."""
        if self.remaining > 0:
            return False
        say(f"[{self.name}] nothing left to train: the checkpoint already reached the total frame count")
        return True

    def result(self) -> dict[str, Any]:
        """The rates over the window (with 95% intervals), frames, iterations and whether stop_after stopped it."""
        return {**outcome_rates(self.window, with_ci=True), "frames": self.frames, "iterations": self.iteration,
                "stopped": self.stopped}

    def batches(self, collector, physics_clock=None) -> Iterator[TensorDictBase]:
        """The collector's batches (:func:`collected`), each counted in ``frames`` and ``iteration`` before the
        loop sees it, until the collector ends or :meth:`end_iteration` stops the run; with the progress bar.
        ``physics_clock`` (:func:`~torchrl_ere.training.builders.physics_clock`): also log each iteration's
        physics wall time, ``time/physics``, and its share of the iteration, ``time/physics_share``."""
        if not hasattr(tqdm, "_lock"):  # tqdm's default lock holds a multiprocessing one, a semaphore a kill leaks
            tqdm.set_lock(threading.RLock())
        self._bar = tqdm(total=self.total_frames, initial=self.frames, unit="frames",
                         disable=not self.cfg.experiment.progress_bar, dynamic_ncols=True)
        self._started = self._lapped = time.perf_counter()
        self._checkpointed_at = time.monotonic()
        physics_before = physics_clock() if physics_clock else 0.0
        for batch in collected(collector, self.cfg.experiment.threads):
            self.batch_frames = batch.numel()
            self.frames += self.batch_frames
            self.iteration += 1
            self.times = {}
            if physics_clock:
                physics_now = physics_clock()
                self.times["time/physics"], physics_before = physics_now - physics_before, physics_now
            yield batch
            if self.stopped or self.signum is not None:
                break
            self._started = self._lapped = time.perf_counter()
        self._bar.close()

    @contextlib.contextmanager
    def collecting(self, collector) -> Iterator[None]:
        """Around the batches: a stop signal (:data:`STOP_SIGNALS`) ends the run at the end of the iteration
        under way, checkpointed, with :class:`Interrupted` (a second one raises it at once); the collector
        is shut down however the block ends (its processes and their semaphores with it)."""
        previous = self._catch_stop_signals()
        try:
            try:
                yield
            finally:
                collector.shutdown()
            if self.signum is not None and not self.last:
                if self.checkpointed < self.iteration:  # the signal came after the iteration's checkpoint check
                    self.save()
                raise Interrupted(self.signum, f"[{self.name}] stopped by {signal.Signals(self.signum).name} at "
                                  f"{self.frames} of {self.total_frames} frames (iteration {self.iteration}, "
                                  f"checkpointed; {time.monotonic() - self._signalled:.1f} s after the signal); "
                                  f"{self._resume_hint()}")
        except Interrupted as stop:
            say(stop.line)
            handler = previous.get(stop.signum)
            if callable(handler) and handler is not signal.default_int_handler:
                handler(stop.signum, None)  # submitit: requeue the job (it then exits) or log and go on
            raise
        finally:
            for signum, handler in previous.items():
                signal.signal(signum, handler)

    def _catch_stop_signals(self) -> dict[int, Any]:
        """Install the stop signals' handler; returns the previous handlers (none outside the main thread,
        where Python cannot take signals)."""
        if threading.current_thread() is not threading.main_thread():
            return {}
        return {signum: signal.signal(signum, self._on_stop_signal) for signum in STOP_SIGNALS}

    def _on_stop_signal(self, signum: int, frame) -> None:
        if self.signum is None:
            self.signum, self._signalled = signum, time.monotonic()
            return
        raise Interrupted(signum, f"[{self.name}] stopped at once by a second signal "
                          f"({signal.Signals(signum).name}): {self._last_checkpoint()}; {self._resume_hint()}")

    def _last_checkpoint(self) -> str:
        if self.checkpointed == 0:
            return "no checkpoint of this run was written yet"
        return (f"the last checkpoint (iteration {self.checkpointed}, "
                f"{self.checkpointed * self.cfg.experiment.batch_size} frames) is whole")

    def _resume_hint(self) -> str:
        if self.checkpointed == 0:
            return "start it again"
        return (f"resume with: python -m {self.command} resume=true "
                f"hydra.run.dir={shlex.quote(str(self.run_dir.absolute()))}")

    @contextlib.contextmanager
    def _whole(self) -> Iterator[None]:
        """An :class:`OutputError` raised within (a full disk) also says which checkpoint is whole."""
        try:
            yield
        except OutputError as err:
            raise OutputError(f"{err}; {self._last_checkpoint()}") from None

    def save(self) -> None:
        """Write the checkpoint (atomically: a failed write leaves the previous one whole)."""
        with self._whole():
            save_checkpoint(self.checkpoint_path, self.state_dict())
        self.checkpointed, self._checkpointed_at = self.iteration, time.monotonic()

    def lap(self, phase: str) -> None:
        """Time ``time/<phase>`` of this iteration: since the last lap (the first: since collection began)."""
        now = time.perf_counter()
        self.times[f"time/{phase}"] = now - self._lapped
        self._lapped = now

    def set_learning_rate(self, optimizer: torch.optim.Optimizer) -> float:
        """The objective's rate for this iteration's update (its schedule over the frames before the batch),
        set on ``optimizer``'s groups."""
        lr = self.cfg.objective.learning_rate(self.cfg.ppo.lr, self.frames - self.batch_frames, self.total_frames)
        for group in optimizer.param_groups:
            group["lr"] = lr
        return lr

    def end_iteration(self, metrics: dict[str, float], **postfix: float) -> None:
        """Log ``metrics`` with the counters and the iteration's times; checkpoint every ``checkpoint_every``
        iterations, ``checkpoint_minutes`` after the last checkpoint, at the last iteration, where
        ``experiment.stop_after`` stops this process and after a stop signal; show ``postfix`` (rates) on
        the progress bar."""
        elapsed = time.perf_counter() - self._started
        if "time/physics" in self.times:
            self.times["time/physics_share"] = self.times["time/physics"] / elapsed
        with self._whole():
            self.sink.log({"train/frames": self.frames, "train/iteration": self.iteration, **metrics, **self.times,
                           "time/iteration": elapsed, "time/fps": self.batch_frames / elapsed}, step=self.frames)
        self.iterations_here += 1
        e = self.cfg.experiment
        self.stopped = e.stop_after is not None and self.iterations_here >= e.stop_after and not self.last
        since = time.monotonic() - self._checkpointed_at
        overdue = e.checkpoint_minutes is not None and since >= 60 * e.checkpoint_minutes
        if (self.iteration % e.checkpoint_every == 0 or overdue or self.last or self.stopped
                or self.signum is not None):
            self.save()
        self._bar.set_postfix({k: f"{v:.2f}" for k, v in postfix.items()}, refresh=False)
        self._bar.update(self.batch_frames)  # after the postfix: the bar shows this batch's rates

    def finish(self, summary: str, so_far: str) -> None:
        """Say the run's last line: the final ``summary``, or where ``experiment.stop_after`` stopped it and
        ``so_far`` (the same rates, worded for an unfinished run)."""
        if self.stopped:
            say(f"[{self.name}] stopped after {self.iterations_here} iterations (experiment.stop_after) at "
                f"{self.frames} of {self.total_frames} frames; continue with resume=true. {so_far}")
        else:
            say(f"[{self.name}] final {summary}  ({self.frames} frames)")
