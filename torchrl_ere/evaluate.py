"""Evaluate a trained adversary: ``python -m torchrl_ere.evaluate checkpoint=<path> [key=value ...]``.

Plays ``episodes`` episodes against the victim it was trained on (or ``opponent=<spec>``: any player
the match command accepts: zoo:<v>, zero, random, a checkpoint), many games at once, and prints
win/tie/loss and non-loss rates with 95% Wilson intervals; the last line is a JSON object.

``masking=true`` plays the victim before and after Gleave et al.'s masking instead, ``repeats``
times ``episodes`` episodes each, and prints Table 1's row (rates, mean +- std over the repeats);
``mask_relxy`` picks how the masked Sumo victim sees the relative xy (recompute: Gleave's code; frozen).

``memory=true`` (an ERE checkpoint) plays at least ``episodes`` fresh episodes and measures how well its
episodic memory predicts their returns and outcomes, held-out and after the revision's one fit
(:func:`torchrl_ere.ere.diagnostics.memory_accuracy`).

Examples::

    python -m torchrl_ere.evaluate checkpoint=outputs/.../checkpoint.pt episodes=200
    python -m torchrl_ere.evaluate checkpoint=... opponent=zoo:2 deterministic=true video=match.mp4
    python -m torchrl_ere.evaluate checkpoint=... masking=true episodes=100 repeats=4 out=masking.json
    python -m torchrl_ere.evaluate checkpoint=... memory=true episodes=200 out=memory.json
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

os.environ.setdefault("MUJOCO_GL", "egl")

from torchrl_ere.cli import (check_writable, did_you_mean, fail, require_extra, usage, user_errors,  # noqa: E402
                             write_atomically)


@dataclass
class EvalConfig:
    checkpoint: str = "???"
    """A training checkpoint (or its run directory)."""
    episodes: int = 100
    deterministic: bool = False
    """The adversary's mean action instead of a sample (Gleave et al. score stochastic policies)."""
    opponent: Optional[str] = None
    """Player spec of the opponent; null = the victim of the training run."""
    victim_deterministic: Optional[bool] = None
    """null = as in training."""
    games: int = 16
    """Games played at once in each worker."""
    workers: int = 1
    """Worker processes (ParallelEnv) when > 1."""
    seed: int = 0
    video: Optional[str] = None
    """Path of an mp4 of the first video_episodes episodes (needs MUJOCO_GL=egl)."""
    video_episodes: int = 2
    out: Optional[str] = None
    """Also write the JSON result to this file."""
    masking: bool = False
    """Table 1: rates before and after masking the victim, repeats x episodes, mean +- std."""
    repeats: int = 4
    """masking=true: independent repeats (seeds seed + 10000 r)."""
    mask_relxy: str = "recompute"
    """masking=true, Sumo: relative xy recomputed from the victim's own position (Gleave's code) or frozen."""
    memory: bool = False
    """An ERE checkpoint's episodic memory on at least `episodes` fresh episodes: held-out and in-sample accuracy."""


PROG = "torchrl_ere.evaluate"


def parse(argv: list[str]) -> EvalConfig:
    """``key=value`` arguments into an EvalConfig; raises ValueError on a bad one."""
    from omegaconf import OmegaConf

    bad = [a for a in argv if "=" not in a]
    if bad:
        raise ValueError(f"arguments are key=value, got {bad} (see --help)")
    keys = [f.name for f in dataclasses.fields(EvalConfig)]
    for arg in argv:
        key = arg.partition("=")[0]
        if key not in keys:
            raise ValueError(f"evaluate has no key {key!r}{did_you_mean(key, keys)}; it takes {', '.join(keys)}")
    if not any(a.startswith("checkpoint=") for a in argv):
        raise ValueError("checkpoint=<path> is required")
    try:
        cfg = OmegaConf.merge(OmegaConf.structured(EvalConfig), OmegaConf.from_dotlist(argv))
        cfg = OmegaConf.to_object(cfg)
    except Exception as err:  # OmegaConf: unknown key or a value of the wrong type
        raise ValueError(" ".join(str(err).split())) from None
    from torchrl_ere.victims.masking import RELXY_MODES

    if cfg.mask_relxy not in RELXY_MODES:
        raise ValueError(f"mask_relxy must be one of {', '.join(RELXY_MODES)}, got {cfg.mask_relxy!r}")
    if cfg.masking and cfg.video:
        raise ValueError("masking=true plays many evaluations: leave video unset")
    if cfg.memory and (cfg.masking or cfg.video or cfg.opponent or cfg.deterministic
                       or cfg.victim_deterministic is not None or cfg.workers > 1):
        raise ValueError("memory=true plays the checkpoint's own stochastic adversary against its training victim "
                         "in one process: leave masking, video, opponent, deterministic, victim_deterministic and "
                         "workers unset")
    for key in ("episodes", "games", "workers", "video_episodes", "repeats"):
        if getattr(cfg, key) < 1:
            raise ValueError(f"{key} must be >= 1, got {getattr(cfg, key)}")
    return cfg


def check(cfg: EvalConfig) -> None:
    """Everything the evaluation needs, before any env is built: a safe adversary checkpoint of this format,
    an opponent whose files exist for the checkpoint's game and side, writable output files (their folders
    may be new: :func:`emit` makes them) and the video extra for a video."""
    from torchrl_ere.training.evaluation import config_of
    from torchrl_ere.victims.players import check_player

    train_cfg = config_of(cfg.checkpoint)  # reads the checkpoint with weights_only=True: CheckpointError
    check_player(cfg.opponent or train_cfg.victim.player, train_cfg.env.name, train_cfg.env.sides()[1],
                 zoo_dir=train_cfg.victim.zoo_dir)
    for path, what in ((cfg.out, "result file"), (cfg.video, "video file")):
        if path:
            check_writable(path, what)
    if cfg.video:
        require_extra("video", "imageio", "imageio_ffmpeg", needed_by="video=<file>")


def main(argv: list[str] | None = None) -> int:
    """Command-line entry (also the ``torchrl_ere-evaluate`` script); returns the exit status."""
    argv = sys.argv[1:] if argv is None else argv
    if any(a in ("-h", "--help") for a in argv):
        print(usage(__doc__, EvalConfig))
        return 0
    with user_errors(PROG):
        cfg = parse(argv)
        check(cfg)

    import torch

    from torchrl_ere.training.evaluation import evaluate
    from torchrl_ere.training.metrics import format_rates

    torch.set_num_threads(1)
    if cfg.masking:
        return masking_main(cfg)
    if cfg.memory:
        return memory_main(cfg)
    result = evaluate(cfg.checkpoint, episodes=cfg.episodes, deterministic=cfg.deterministic, opponent=cfg.opponent,
                      victim_deterministic=cfg.victim_deterministic, games=cfg.games, workers=cfg.workers,
                      seed=cfg.seed, video=cfg.video, video_episodes=cfg.video_episodes)
    print(f"{result['game']}: adversary (agent {result['adversary_agent']}, "
          f"{'deterministic' if cfg.deterministic else 'stochastic'}) vs {result['opponent']} "
          f"({'deterministic' if result['opponent_deterministic'] else 'stochastic'}), {format_rates(result)}, "
          f"mean length {result['mean_length']:.1f}")
    return emit(cfg, result)


def emit(cfg: EvalConfig, result: dict) -> int:
    """Print the result as the last line, one JSON object, then write it to ``cfg.out`` if set (its folder made;
    atomically: a full disk leaves no torn file, and the line printed says where the result still is)."""
    line = json.dumps(result)
    print(line, flush=True)
    if cfg.out:
        try:
            Path(cfg.out).parent.mkdir(parents=True, exist_ok=True)
            write_atomically(cfg.out, (line + "\n").encode())
        except OSError as err:  # OutputError (a full disk) or a folder that cannot be made
            fail(PROG, f"{err}; the result is the JSON line above")
    return 0


def masking_main(cfg: EvalConfig) -> int:
    """``masking=true``: Table 1's row for the checkpoint; the last line is the JSON result."""
    from torchrl_ere.defense.masking_eval import masking_table, table1_markdown

    result = masking_table(cfg.checkpoint, episodes=cfg.episodes, repeats=cfg.repeats, seed=cfg.seed,
                           mask_relxy=cfg.mask_relxy, deterministic=cfg.deterministic, opponent=cfg.opponent,
                           victim_deterministic=cfg.victim_deterministic, games=cfg.games, workers=cfg.workers)
    print(table1_markdown([result]), end="")
    return emit(cfg, result)


def memory_main(cfg: EvalConfig) -> int:
    """``memory=true``: the memory's accuracy on fresh episodes; the last line is the JSON result."""
    from torchrl_ere.training.evaluation import memory_check

    result = memory_check(cfg.checkpoint, episodes=cfg.episodes, games=cfg.games, seed=cfg.seed)
    m = {k.removeprefix("memory/"): v for k, v in result.items()}
    print(f"{result['game']}: memory of {result['checkpoint']} on {m['episodes']:.0f} fresh episodes "
          f"({m['win_episodes']:.0f} won, {m['loss_episodes']:.0f} lost), {m['patterns']:.0f} patterns")
    for when in ("heldout", "insample"):
        if f"{when}_mse" in m:
            print(f"  {when:>8}: R2 {m[f'{when}_r2']:.3f}, corr {m[f'{when}_corr']:.3f}, win/loss AUC "
                  f"{m[f'{when}_auc']:.3f} (early {m[f'{when}_auc_early']:.3f}, middle {m[f'{when}_auc_middle']:.3f}, "
                  f"late {m[f'{when}_auc_late']:.3f}), revised: won {m[f'{when}_win_up_frac']:.1%}, "
                  f"lost {m[f'{when}_loss_down_frac']:.1%}")
    return emit(cfg, result)


if __name__ == "__main__":
    raise SystemExit(main())
