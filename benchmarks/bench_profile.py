"""Where a collected frame's time goes: physics, rules, victim, policy, env wrappers, collector.

Builds the training run's own collector (``make_collector`` from the composed Hydra config, so the
layout is exactly what ``python -m torchrl_ere.train`` collects with) and times its phases by wrapping
the methods that do them, for N games in one process at each N in ``--games``:

* ``physics``: the CPU time of ``frame_skip`` x ``mj_step`` + ``mj_rnePostConstraint`` summed over the
  worker threads, divided by the thread count (the wall time the physics needs when no thread waits);
* ``dispatch``: the rest of ``Physics.step`` (thread hand-off, waiting for the slowest game, copying the
  fields the rules read);
* ``rules``: the rest of ``step_games`` / ``reset_games`` (clipping, observations, judging, reset noise);
* ``victim``: the victim's forward (``VictimRunner.act``);
* ``env``: the rest of ``AdversaryEnv._step`` / ``_reset`` (conversions, output tensordicts);
* ``transforms``: the rest of ``step_and_maybe_reset`` (TorchRL's env machinery and transforms);
* ``policy``: the acting policy's forward (normaliser, actor, sampling);
* ``collector``: the rest of ``Collector.rollout`` (carrier updates, stacking, trajectory ids).

Per phase: microseconds per frame and share of the batch. The batches measured come after every game
has played ``--warmup-steps`` steps, so every game is past its first landing and the rates are those
of whole episodes. ``--set k=v`` passes overrides to the config (e.g. ``experiment.threads=1``). The
batches are collected on one torch thread, as training collects them (``training.harness.collected``).

Run: ``python benchmarks/bench_profile.py --games 32 128 512`` (writes
``benchmarks/results/bench_profile.json``).
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import sys
import threading
import time
from collections import defaultdict
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import torch  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # this checkout's torchrl_ere and benchmarks, installed or not
from benchmarks import started  # noqa: E402
from torchrl_ere.provenance import load_average, write_json  # noqa: E402

RESULTS = REPO / "benchmarks" / "results" / "bench_profile.json"
PHASES = ("physics", "dispatch", "rules", "victim", "env", "transforms", "policy", "collector")
_MISSING = object()


class Clock:
    """Inclusive seconds per wrapped method (main thread), and physics seconds summed over threads."""

    def __init__(self):
        self.inclusive: dict[str, float] = defaultdict(float)
        self.physics = 0.0
        self._lock = threading.Lock()
        self._patched: list[tuple[object, str, object]] = []  # (owner, name, what was there), for restore()

    def patch(self, owner, name: str, value) -> None:
        self._patched.append((owner, name, owner.__dict__.get(name, _MISSING) if hasattr(owner, "__dict__") else _MISSING))
        setattr(owner, name, value)

    def restore(self) -> None:
        """Undo every patch, latest first (the next profile wraps the originals, not these wrappers)."""
        for owner, name, value in reversed(self._patched):
            if value is _MISSING:
                delattr(owner, name)
            else:
                setattr(owner, name, value)
        self._patched.clear()

    def wrap(self, owner, name: str, label: str) -> None:
        original = getattr(owner, name)

        @functools.wraps(original)
        def timed(*args, **kwargs):
            start = time.perf_counter()
            try:
                return original(*args, **kwargs)
            finally:
                self.inclusive[label] += time.perf_counter() - start

        self.patch(owner, name, timed)

    def reset(self) -> None:
        self.inclusive.clear()
        self.physics = 0.0


def instrument(clock: Clock, collector, policy) -> None:
    from torchrl_ere.games import physics as physics_module
    from torchrl_ere.games.base import CompetitiveGame
    from torchrl_ere.games.torchrl_env import AdversaryEnv
    from torchrl_ere.games.victim_protocol import VictimRunner

    step, rne = mujoco.mj_step, mujoco.mj_rnePostConstraint

    # CPU time of the calling thread: waiting for the GIL after MuJoCo releases it is not physics.
    def timed_step(m, d, nstep):  # the module's calls resolve mujoco.mj_step at call time
        start = time.thread_time()
        step(m, d, nstep)
        elapsed = time.thread_time() - start
        with clock._lock:
            clock.physics += elapsed

    def timed_rne(m, d):
        start = time.thread_time()
        rne(m, d)
        elapsed = time.thread_time() - start
        with clock._lock:
            clock.physics += elapsed

    clock.patch(physics_module, "mujoco", type("TimedMujoco", (), {"__getattr__": lambda self, k: getattr(mujoco, k),
                                                     "mj_step": staticmethod(timed_step),
                                                     "mj_rnePostConstraint": staticmethod(timed_rne)})())
    clock.wrap(physics_module.Physics, "step", "Physics.step")
    clock.wrap(physics_module.Physics, "reset_state", "Physics.reset_state")
    clock.wrap(CompetitiveGame, "step_games", "step_games")
    clock.wrap(CompetitiveGame, "reset_games", "reset_games")
    clock.wrap(VictimRunner, "act", "victim")
    clock.wrap(AdversaryEnv, "_step", "AdversaryEnv._step")
    clock.wrap(AdversaryEnv, "_reset", "AdversaryEnv._reset")
    clock.wrap(collector.env, "step_and_maybe_reset", "step_and_maybe_reset")
    clock.wrap(collector, "rollout", "rollout")
    clock.wrap(policy, "forward", "policy")


def phases(clock: Clock, threads: int) -> dict[str, float]:
    t = clock.inclusive
    physics = clock.physics / threads
    env_total = t["AdversaryEnv._step"] + t["AdversaryEnv._reset"]
    game_total = t["step_games"] + t["reset_games"]
    return {
        "physics": physics,
        "dispatch": t["Physics.step"] + t["Physics.reset_state"] - physics,
        "rules": game_total - t["Physics.step"] - t["Physics.reset_state"],
        "victim": t["victim"],
        "env": env_total - game_total - t["victim"],
        "transforms": t["step_and_maybe_reset"] - env_total,
        "policy": t["policy"],
        "collector": t["rollout"] - t["step_and_maybe_reset"] - t["policy"],
        "total": t["rollout"],
    }


def profile(n: int, batch: int, warmup_steps: int, measured: int, overrides: list[str]) -> dict:
    from hydra import compose, initialize_config_dir

    from torchrl_ere import CONFIG_DIR
    from torchrl_ere.training.builders import OBS_KEY, acting_policy, make_collector, make_env, make_normalizer, make_policy
    from torchrl_ere.training.config import register_configs, to_train_config
    from torchrl_ere.training.harness import collected

    register_configs()
    with initialize_config_dir(str(CONFIG_DIR), version_base="1.3"):
        cfg = to_train_config(compose("config", overrides=[
            f"experiment.games_per_worker={n}", f"experiment.frames_per_batch={batch}", *overrides]))
    warmup = max(1, -(-warmup_steps * n // batch))  # batches until every game has played warmup_steps
    torch.manual_seed(0)
    probe = make_env(cfg, seed=0, workers=1, games_per_worker=1)
    obs_dim, action_dim = probe.observation_spec[OBS_KEY].shape[-1], probe.action_spec.shape[-1]
    probe.close()
    actor = make_policy(cfg, obs_dim, action_dim, torch.device("cpu")).actor
    policy = acting_policy(make_normalizer(cfg, obs_dim), actor)
    collector = make_collector(cfg, policy, seed=0, total_frames=batch * (warmup + measured),
                               device=torch.device("cpu"))
    clock = Clock()
    instrument(clock, collector, policy)
    threads = cfg.experiment.threads_per_worker
    rows, frames = [], 0
    try:
        for i, data in enumerate(collected(collector, cfg.experiment.threads)):  # training's torch threads
            if i >= warmup:
                rows.append(phases(clock, threads))
                frames += data.numel()
            clock.reset()
    finally:
        clock.restore()
        collector.shutdown()
    total = {k: sum(r[k] for r in rows) for k in rows[0]}
    return {"games": n, "warmup_batches": warmup, "threads_per_worker": threads, "torch_threads": cfg.experiment.threads, "batch": batch,
            "frames_measured": frames, "frames_per_s": frames / total["total"],
            "us_per_frame": {k: 1e6 * v / frames for k, v in total.items()},
            "share": {k: total[k] / total["total"] for k in PHASES}}


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--games", nargs="+", type=int, default=[32, 128, 512])
    parser.add_argument("--batch", type=int, default=16_384)
    parser.add_argument("--warmup-steps", type=int, default=300,
                        help="steps every game plays before the measured batches (past the landing of its first episode)")
    parser.add_argument("--measured", type=int, default=2, help="batches measured")
    parser.add_argument("--set", nargs="*", default=["victim.spec=zoo:1"], help="config overrides")
    parser.add_argument("--label", default="", help="name of this configuration in the results file")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    record = started(__file__, argv)
    results = [profile(n, args.batch, args.warmup_steps, args.measured, args.set) for n in args.games]
    print(f"{'games':>6} {'frames/s':>9} " + " ".join(f"{p:>10}" for p in PHASES) + "   (us per frame, share)")
    for r in results:
        cells = " ".join(f"{r['us_per_frame'][p]:5.0f} {r['share'][p]:4.0%}" for p in PHASES)
        print(f"{r['games']:>6} {r['frames_per_s']:9.0f} {cells}")
    entry = {"label": args.label, "overrides": args.set, "results": results, "load_average_at_end": load_average(),
             "provenance": record}  # per entry: the file gathers the entries of several runs, one per label
    previous = json.loads(args.out.read_text()) if args.out.exists() else {}
    previous[args.label or "default"] = entry
    write_json(args.out, previous)
    print(f"wrote {args.out} [{args.label or 'default'}]\nreproduce: {record['command']}")
    return entry


if __name__ == "__main__":
    main()
