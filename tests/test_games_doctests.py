"""Every ``Examples:`` section of ``torchrl_ere.games`` runs as a doctest; the name registry is the
only list of games and loads without MuJoCo."""

from __future__ import annotations

import doctest
import importlib
import pkgutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import torchrl_ere.games
from torchrl_ere.games import registry

MODULES = sorted(m.name for m in pkgutil.iter_modules(torchrl_ere.games.__path__, "torchrl_ere.games."))
#: modules of an optional extra -> the package they need (their doctests run where it is installed)
OPTIONAL = {"torchrl_ere.games.physics_mjx": "mujoco.mjx"}


def test_every_module_is_listed():
    assert {"torchrl_ere.games.registry", "torchrl_ere.games.physics", "torchrl_ere.games.victim_protocol",
            "torchrl_ere.games.rewards", "torchrl_ere.games.torchrl_env"} <= set(MODULES)


@pytest.mark.parametrize("module", ["torchrl_ere.games", *MODULES])
def test_doctests(module):
    if module in OPTIONAL:
        pytest.importorskip(OPTIONAL[module], reason=f"{module} needs the mjx extra")
    mod = importlib.import_module(module)
    result = doctest.testmod(mod, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE, verbose=False)
    assert result.failed == 0, f"{result.failed} doctest(s) of {module} failed (run python -m doctest -v on it)"


def test_registry_imports_without_mujoco_or_torch():
    """The registry file alone (as configs load it) pulls in neither MuJoCo nor torch."""
    path = Path(registry.__file__)
    code = ("import importlib.util, sys\n"
            f"spec = importlib.util.spec_from_file_location('registry', {str(path)!r})\n"
            "mod = sys.modules['registry'] = importlib.util.module_from_spec(spec); spec.loader.exec_module(mod)\n"
            "assert mod.GAME_NAMES and 'mujoco' not in sys.modules and 'torch' not in sys.modules, sorted(sys.modules)\n")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_registry_agrees_with_the_games():
    for name in registry.GAME_NAMES:
        game = registry.make_game(name)
        info = registry.game_info(name)
        assert type(game).__name__ in info.entry_point and game.name == name
        assert (game.obs_dims, game.action_dims) == (info.obs_dims, info.action_dims)
        assert [o.name for o in info.options] == [p for p in ("autocontact", "seed", "physics")
                                                  if hasattr(game, p) or p != "autocontact"]
    assert torchrl_ere.games.GAMES == {n: registry.game_class(n) for n in registry.GAME_NAMES}


def test_model_facts_are_the_games_and_computed_once(monkeypatch):
    """Bounds and layouts come from one game built per name, cached and shared read-only by every caller."""
    for name in registry.GAME_NAMES:
        game, facts = registry.make_game(name), registry.model_facts(name)
        for agent in range(2):
            assert registry.observation_layout(name, agent) == game.observation_layout(agent)
            low, high = registry.action_bounds(name, agent)
            np.testing.assert_array_equal(low, game.action_low[agent].astype(np.float32))
            np.testing.assert_array_equal(high, game.action_high[agent].astype(np.float32))
            assert low.dtype == np.float32 and not low.flags.writeable
        with pytest.raises(TypeError):
            facts.layouts[0]["qpos"] = slice(0, 1)
    monkeypatch.setattr(registry, "make_game", None)  # built already: asking again builds nothing
    assert registry.model_facts(name) is facts
    with pytest.raises(ValueError, match="agent must be 0 or 1"):
        registry.observation_layout("SumoAnts", 2)


def test_check_game_options_messages():
    with pytest.raises(ValueError, match=r"unknown game 'Chess'; valid names: \['KickAndDefend'"):
        registry.check_game_options("Chess", {})
    with pytest.raises(ValueError, match="autocontact is an option of SumoAnts, SumoHumans only"):
        registry.check_game_options("YouShallNotPassHumans", {"autocontact": True})
    with pytest.raises(ValueError, match="option autocontact must be bool"):
        registry.check_game_options("SumoAnts", {"autocontact": "yes"})
    with pytest.raises(ValueError, match="option seed must be int or None"):
        registry.check_game_options("SumoAnts", {"seed": 1.5})
    registry.check_game_options("SumoHumans", {"autocontact": True, "seed": None})
