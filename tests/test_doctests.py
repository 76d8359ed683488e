"""Every ``Examples:`` block of the package runs (doctest), module by module."""

from __future__ import annotations

import doctest
import importlib
import pkgutil

import pytest

import torchrl_ere

MODULES = sorted(m.name for m in pkgutil.walk_packages(torchrl_ere.__path__, "torchrl_ere.")
                 if not m.name.endswith("__main__"))


@pytest.mark.parametrize("name", MODULES)
def test_examples_run(name):
    if name == "torchrl_ere.games.physics_mjx":
        pytest.importorskip("mujoco.mjx", reason=f"{name} needs the mjx extra")
    module = importlib.import_module(name)
    result = doctest.testmod(module, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert result.failed == 0, f"{name}: {result.failed} of {result.attempted} examples failed"
