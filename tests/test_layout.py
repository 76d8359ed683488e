"""The packages form a tree: no import circle among torchrl_ere's subpackages and top-level modules.

Every ``import`` statement of every module (function-level ones too: a lazy import is still an arrow)
is read with :mod:`ast`, and the arrows between the parts (``games``, ``victims``, ``ere``,
``training``, ``defense``, and the top-level modules ``train``, ``retrain``, ``evaluate``, ``match``,
``report``, ``cli``, ``gym_adversary``) are collected. The root package ``torchrl_ere/__init__.py``
is the facade over them all (it registers the Gymnasium ids and re-exports), so it is no node.
Run as a script to print the arrows: ``python tests/test_layout.py``.
"""

from __future__ import annotations

import ast
from collections import defaultdict
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "torchrl_ere"
# Arrows that must not exist (from, to): the games know nothing of the players they embed, nor of
# ERE or its training; ERE knows nothing of the games (and so of MuJoCo) nor of its training.
FORBIDDEN = {("games", "victims"), ("games", "ere"), ("games", "training"), ("games", "defense"),
             ("ere", "games"), ("ere", "training"), ("ere", "victims"), ("ere", "defense")}


def parts() -> set[str]:
    """The nodes: each subpackage and each top-level module of torchrl_ere."""
    return {p.name for p in PACKAGE.iterdir() if (p / "__init__.py").is_file()} | {
        p.stem for p in PACKAGE.glob("*.py") if p.name != "__init__.py"}


def imported_modules(path: Path) -> set[str]:
    """Absolute names of the modules (or ``module.name``) that the file at ``path`` imports."""
    module = ".".join(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    package = module.rsplit(".", 1)[0] if path.name != "__init__.py" else module.removesuffix(".__init__")
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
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


def circles(edges) -> list[list[str]]:
    """The strongly connected parts of more than one node (Tarjan), each a circle of imports."""
    graph = defaultdict(set)
    for a, b in edges:
        graph[a].add(b)
    index, low, stack, on_stack, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_the_scan_sees_the_arrows_that_exist():
    found = arrows()
    assert {"games", "victims", "ere", "training", "defense", "train", "gym_adversary"} <= parts()
    assert "torchrl_ere/victims/players.py" not in found  # paths are relative to the package
    assert "victims/players.py" in found["victims", "games"] and ("gym_adversary", "victims") in found
    assert circles({("a", "b"), ("b", "c"), ("c", "a"), ("c", "d")}) == [["a", "b", "c"]]


def test_no_import_circle():
    found = arrows()
    assert not circles(found), "import circles: " + "; ".join(
        " <-> ".join(c) + " via " + ", ".join(f"{a}->{b} ({sorted(found[a, b])})" for a, b in found
                                            if a in c and b in c) for c in circles(found))


def test_no_forbidden_arrow():
    found = arrows()
    bad = {edge: sorted(found[edge]) for edge in FORBIDDEN if edge in found}
    assert not bad, f"forbidden imports (from, to): {bad}"


def test_ere_knows_nothing_of_mujoco():
    users = [str(p.relative_to(PACKAGE)) for p in (PACKAGE / "ere").rglob("*.py")
             if any(n.split(".")[0] in ("mujoco", "gymnasium") for n in imported_modules(p))]
    assert not users, f"ere imports MuJoCo or Gymnasium: {users}"


if __name__ == "__main__":
    for (a, b), modules in sorted(arrows().items()):
        print(f"{a:>14} -> {b:<14} {', '.join(sorted(modules))}")
    print("circles:", circles(arrows()) or "none")
