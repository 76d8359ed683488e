"""The packages form layers: every import points down, so nothing below a command imports one.

Every ``import`` statement of every module (function-level ones too: a lazy import is still an arrow)
is read with :mod:`ast`, and the arrows between the parts (each subpackage and each top-level module)
are collected. The rule, :data:`LAYERS` bottom to top: a part imports only parts of lower layers.
So the games and ERE know nothing of each other nor of the players, training or commands above them;
nothing below the commands imports a command, or ``hydra_cli``, their shared Hydra entry; and the tree
has no import circle. Every part must sit in a layer: a new module is placed here, on purpose.

The root package ``torchrl_ere/__init__.py`` is no node (every module imports it first): it may load,
when it is imported, only the standard library, Gymnasium and the games package (the Gymnasium ids),
so that ``import torchrl_ere`` or any subpackage loads neither torch, MuJoCo nor a command
(:data:`ROOT_IMPORTS`, and a fresh interpreter to show it).
Run as a script to print the arrows: ``python tests/test_layout.py``.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "torchrl_ere"
COMMANDS = ("train", "retrain", "evaluate", "match", "report", "download_zoo")
LAYERS = (  # bottom to top
    ("cli", "provenance", "statistics", "running_moments"),  # shared: one-line user errors, result records,
                                                             # intervals, the normalisers' running moments
    ("games", "ere"),                     # the games on MuJoCo; the method on TorchRL
    ("composition",),                     # a command's config composed as Hydra does, checked against the method
    ("victims",),                         # the players the games embed
    ("training", "gym_adversary"),        # training an adversary; the adversary as a Gymnasium env
    ("defense",),                         # retraining the victim, on the training run's frame
    ("hydra_cli",),                       # the Hydra commands' shared entry
    COMMANDS,                             # on top: nothing imports them
)
LAYER = {part: rank for rank, layer in enumerate(LAYERS) for part in layer}
#: What the root package may import when it loads (``torchrl_ere.<part>`` names a part).
ROOT_IMPORTS = {"gymnasium", "torchrl_ere.games"}


def parts() -> set[str]:
    """The nodes: each subpackage and each top-level module of torchrl_ere."""
    return {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").is_file()} | {
        p.stem for p in PACKAGE.glob("*.py") if p.name != "__init__.py"}


def imported_modules(path: Path, tree: ast.AST | None = None) -> set[str]:
    """Absolute names of the modules (or ``module.name``) that the file at ``path`` (or ``tree`` of it) imports."""
    module = ".".join(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    package = module.rsplit(".", 1)[0] if path.name != "__init__.py" else module.removesuffix(".__init__")
    names = set()
    for node in ast.walk(tree or ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: resolved against this file's package
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([base] if base else []))
            names |= {base} | {f"{base}.{alias.name}" for alias in node.names}
    return names


def arrows() -> dict[tuple[str, str], set[str]]:
    """``(from part, to part)`` -> the modules that import across it."""
    nodes, found = parts(), defaultdict(set)
    for path in PACKAGE.rglob("*.py"):
        rel = path.relative_to(PACKAGE)
        source = rel.parts[0] if len(rel.parts) > 1 else rel.stem
        if source == "__init__":
            continue
        for name in imported_modules(path):
            bits = name.split(".")
            if bits[0] == "torchrl_ere" and len(bits) > 1 and bits[1] in nodes and bits[1] != source:
                found[source, bits[1]].add(str(rel))
    return dict(found)


def root_imports() -> set[str]:
    """What the root package imports when it loads (every import outside a function: those are lazy)."""
    path = PACKAGE / "__init__.py"
    tree = ast.parse(path.read_text(), str(path))
    lazy = {id(node) for function in ast.walk(tree) if isinstance(function, (ast.FunctionDef, ast.AsyncFunctionDef))
            for node in ast.walk(function)}
    eager = ast.Module(body=[node for node in ast.walk(tree) if isinstance(node, (ast.Import, ast.ImportFrom))
                             and id(node) not in lazy], type_ignores=[])
    names = set()
    for name in imported_modules(path, eager):
        bits = name.split(".")
        names.add(".".join(bits[:2]) if bits[0] == "torchrl_ere" else bits[0])
    return names


def test_the_scan_sees_the_arrows_that_exist():
    found = arrows()
    assert {"games", "victims", "ere", "training", "defense", "train", "gym_adversary"} <= parts()
    assert "torchrl_ere/victims/players.py" not in found  # paths are relative to the package
    assert "victims/players.py" in found["victims", "games"] and ("gym_adversary", "victims") in found
    assert ("train", "hydra_cli") in found and ("training", "cli") in found
    assert {"pathlib", "gymnasium", "torchrl_ere.games"} <= root_imports() and "torchrl_ere.ere" not in root_imports()


def test_every_part_sits_in_one_layer():
    placed = [part for layer in LAYERS for part in layer]
    assert len(placed) == len(set(placed)), f"a part in two layers: {placed}"
    assert set(placed) == parts(), (f"parts without a layer: {sorted(parts() - set(placed))}; "
                                    f"layers naming no part: {sorted(set(placed) - parts())}")


def test_every_import_points_down():
    found = arrows()
    bad = {f"{a} -> {b}": sorted(found[a, b]) for a, b in sorted(found) if LAYER[a] <= LAYER[b]}
    assert not bad, f"imports that do not point to a lower layer (LAYERS): {bad}"


def test_the_root_package_loads_only_gymnasium_and_the_games():
    heavy = {name for name in root_imports() if name not in ROOT_IMPORTS and name not in sys.stdlib_module_names}
    assert not heavy, f"torchrl_ere/__init__.py imports {sorted(heavy)} when it loads: import them lazily"


@pytest.mark.slow  # a fresh interpreter imports torch
def test_training_loads_no_command_and_the_adversary_ids_make_envs():
    above = ("gym_adversary", "hydra_cli", *COMMANDS)
    code = ("import sys, gymnasium, torchrl_ere.training, torchrl_ere.defense; "
            f"print(*[m for m in {above!r} if 'torchrl_ere.' + m in sys.modules]); "
            "env = gymnasium.make('torchrl_ere/SumoAnts-adversary-v0', victim='zero'); "
            "print(env.reset(seed=0)[0].shape, 'torchrl_ere.gym_adversary' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=180,
                         env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)})
    assert out.returncode == 0, out.stderr[-3000:]
    assert out.stdout.splitlines() == ["", "(137,) True"], out.stdout


def test_ere_knows_nothing_of_mujoco():
    users = [str(p.relative_to(PACKAGE)) for p in (PACKAGE / "ere").rglob("*.py")
             if any(n.split(".")[0] in ("mujoco", "gymnasium") for n in imported_modules(p))]
    assert not users, f"ere imports MuJoCo or Gymnasium: {users}"


if __name__ == "__main__":
    for (a, b), modules in sorted(arrows().items()):
        print(f"{a:>14} -> {b:<14} {', '.join(sorted(modules))}")
    print("root package loads:", ", ".join(sorted(root_imports())))
