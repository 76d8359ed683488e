"""Resuming a run from its own folder: the checkpoint's config is the truth, overrides may only tune.

``python -m torchrl_ere.train resume=true hydra.run.dir=R`` continues the run in ``R`` under the
config stored in ``R/checkpoint.pt`` (written by the run itself, so it survives Hydra rewriting
``R/.hydra/`` and never depends on what the defaults are today). Overrides given with the resume
are compared with that config, key by key:

- ``experiment.stop_after`` (one process's planned interruption) is not carried over;
- keys in :data:`RESUMABLE` (how long, how often, where to log, on which device and threads; none of
  them changes what is trained) may differ: they are applied and recorded in ``R/resumes.jsonl``;
- any other key that differs (game, victim, revision, objective, memory and network sizes, seed,
  frames per batch, the game layout, ...) refuses the resume with one line naming each key and both
  values.

An override names its keys: ``seed=3`` names ``seed``; a group choice ``victim=zero`` or
``experiment=smoke`` names every key of that group, as composed.

Examples:
    >>> flatten({"a": {"b": 1, "c": [2]}, "d": None})
    {'a.b': 1, 'a.c': [2], 'd': None}
    >>> resumable("logger.backend"), resumable("experiment.total_frames"), resumable("seed")
    (True, True, False)
"""

from __future__ import annotations

import datetime
import json
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from torchrl_ere.cli import append
from torchrl_ere.training.checkpoint import CHECKPOINT_NAME, load_checkpoint
from torchrl_ere.training.config import TrainConfig, to_train_config

#: Keys (or key prefixes ending in ".") a resume may change: none changes what is trained.
RESUMABLE = ("experiment.total_frames", "experiment.checkpoint_every", "experiment.checkpoint_minutes",
             "experiment.stop_after",
             "experiment.progress_bar", "experiment.window", "experiment.threads", "experiment.threads_per_worker",
             "logger.", "device", "victim.zoo_dir", "resume", "resume_from",
             "evaluation.", "zoo_dir")  # the last two: victim retraining (torchrl_ere.retrain)
RESUMES_NAME = "resumes.jsonl"


def flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested dicts -> ``{"a.b": value}`` (lists are values)."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, name + "."))
        else:
            out[name] = value
    return out


def unflatten(flat: Mapping[str, Any]) -> dict[str, Any]:
    """Inverse of :func:`flatten`."""
    out: dict[str, Any] = {}
    for name, value in flat.items():
        *parents, leaf = name.split(".")
        node = out
        for part in parents:
            node = node.setdefault(part, {})
        node[leaf] = value
    return out


def resumable(key: str) -> bool:
    """Whether a resume may change ``key``."""
    return any(key == k or (k.endswith(".") and key.startswith(k)) for k in RESUMABLE)


def override_names(overrides: Sequence[str]) -> list[str]:
    """The config keys named by command-line overrides (``hydra.*`` left out)."""
    names = []
    for override in overrides:
        name = override.partition("=")[0].lstrip("+~")
        if name.split("@")[0] and not name.startswith("hydra"):
            names.append(name.split("@")[0])
    return names


def requested_values(composed: Mapping[str, Any], overrides: Sequence[str]) -> dict[str, Any]:
    """The values of the keys the overrides name, taken from the composed config (flattened)."""
    flat = flatten(composed)
    names = override_names(overrides)
    return {k: v for k, v in flat.items() if any(k == n or k.startswith(n + ".") for n in names)}


#: Config keys renamed since a checkpoint was written, old -> new (a key, or a group moved whole): a run of an
#: earlier release still resumes and evaluates.
RENAMED_KEYS = {"revision.n": "revision.group_size", "mode": "opponents"}


def upgraded(saved: Mapping[str, Any]) -> dict[str, Any]:
    """A checkpoint's saved config with the keys of :data:`RENAMED_KEYS` renamed (unchanged when it has none)."""
    def renamed(key: str) -> str:
        old = next((old for old in RENAMED_KEYS if key == old or key.startswith(old + ".")), None)
        return key if old is None else RENAMED_KEYS[old] + key[len(old):]

    flat = flatten(saved)
    if all(renamed(key) == key for key in flat):
        return dict(saved)
    return unflatten({renamed(key): value for key, value in flat.items()})


def resume_config(run_dir: str | Path, requested: Mapping[str, Any], *, resume_from: str | None = None,
                  to_config: Callable[[Any], Any] = to_train_config
                  ) -> tuple[TrainConfig, dict[str, tuple[Any, Any]], dict[str, Any]]:
    """The config a resume of ``run_dir`` runs under: the checkpoint's, with the allowed ``requested`` changes.

    ``to_config`` validates the merged config (the training run's by default; retraining passes its own).

    Returns ``(config, changes, checkpoint state)``; ``changes`` maps each changed key to
    ``(run's value, new value)``. Raises ``CheckpointError`` (no, corrupt or unsafe checkpoint) or
    ``ValueError`` naming every contradicting key.
    """
    source = Path(resume_from) if resume_from else Path(run_dir) / CHECKPOINT_NAME
    state = load_checkpoint(source)
    if "config" not in state:
        raise ValueError(f"checkpoint {source} holds no training config: it cannot be resumed")
    saved = flatten(upgraded(state["config"]))
    unknown = sorted(k for k in requested if k not in saved)
    if unknown:
        raise ValueError(f"cannot resume {run_dir}: its config has no key {', '.join(unknown)}")
    conflicts = [f"{k} (run: {saved[k]!r}, override: {v!r})" for k, v in requested.items()
                 if v != saved[k] and not resumable(k)]
    if conflicts:
        raise ValueError(f"cannot resume {run_dir} with overrides that change what it trains: {'; '.join(conflicts)}. "
                         "Resume with only resume=true hydra.run.dir=<run dir> (plus experiment.total_frames, "
                         "logger.*, device, thread or checkpoint settings), or start a new run")
    changes = {k: (saved[k], v) for k, v in requested.items() if v != saved[k] and k not in ("resume", "resume_from")}
    # stop_after is a planned interruption of one process, not part of the run: a resume runs to the end.
    merged = {**saved, "experiment.stop_after": requested.get("experiment.stop_after"),
              **{k: v for k, (_, v) in changes.items()}, "resume": True, "resume_from": resume_from}
    return to_config(unflatten(merged)), changes, state


def record_resume(run_dir: str | Path, state: Mapping[str, Any], changes: Mapping[str, tuple[Any, Any]],
                  argv: Sequence[str]) -> None:
    """Append one line to ``<run_dir>/resumes.jsonl``: when, from which frame, which settings changed."""
    row = {"time": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
           "frames": int(state["frames"]), "iteration": int(state["iteration"]),
           "changes": {k: [old, new] for k, (old, new) in changes.items()}, "argv": list(argv)}
    append(Path(run_dir) / RESUMES_NAME, (json.dumps(row) + "\n").encode())
