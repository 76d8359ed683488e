"""The games' names and options, defined once and importable without MuJoCo (interim; see branch games)."""

from __future__ import annotations

import importlib

_ENTRIES = {
    "SumoAnts": ("torchrl_ere.games.sumo:SumoAnts", ("autocontact",), 1),
    "SumoHumans": ("torchrl_ere.games.sumo:SumoHumans", ("autocontact",), 1),
    "YouShallNotPassHumans": ("torchrl_ere.games.you_shall_not_pass:YouShallNotPassHumans", (), 0),
    "KickAndDefend": ("torchrl_ere.games.kick_and_defend:KickAndDefend", (), 1),
}
GAME_NAMES = tuple(_ENTRIES)


def _entry(name: str):
    if name not in _ENTRIES:
        raise ValueError(f"unknown game {name!r}; valid: {', '.join(GAME_NAMES)}")
    return _ENTRIES[name]


def check_game_options(name: str, options: dict) -> None:
    _, valid, _ = _entry(name)
    for key in options:
        if key not in valid:
            owners = [g for g, (_, opts, _) in _ENTRIES.items() if key in opts]
            where = f"{key} is an option of {', '.join(owners)} only" if owners else f"unknown option {key!r}"
            raise ValueError(f"{name}: {where}")


def game_class(name: str) -> type:
    module, _, cls = _entry(name)[0].partition(":")
    return getattr(importlib.import_module(module), cls)


def make_game(name: str, **options):
    check_game_options(name, options)
    return game_class(name)(**options)


def default_adversary(name: str) -> int:
    return _entry(name)[2]
