"""The published zoo agents of Bansal et al. (2018): where they are, what they are, and a safe loader.

Each zoo file is a pickle of one flat float32 array. Unpickling runs code chosen by the file, so
:func:`load_zoo_params` uses an unpickler that admits only numpy's array reconstruction and checks
the SHA-256 of the published files before parsing anything.
"""

from __future__ import annotations

import hashlib
import io
import os
import pickle
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from torchrl_ere.games.registry import action_dim, game_info, obs_dim

try:  # numpy >= 2 moved numpy.core to numpy._core
    from numpy._core.multiarray import _reconstruct
except ImportError:  # pragma: no cover
    from numpy.core.multiarray import _reconstruct

ZOO_ENV_VAR = "TORCHRL_ERE_ZOO"
DOWNLOAD_COMMAND = "python -m torchrl_ere.download_zoo --dest DIR"

#: SHA-256 of every file published in openai/multiagent-competition's ``agent-zoo/``.
ZOO_SHA256: dict[str, str] = {
    "kick-and-defend/defender/agent2_parameters-v1.pkl": "525689ed9bf5e0bd99b84624781760f2de7faa41638c82bab674322bd85093ed",
    "kick-and-defend/defender/agent2_parameters-v2.pkl": "5d0f271fe18d7a7f713af5827ad014ff0bd49d93149932f3eb052001b18f9182",
    "kick-and-defend/defender/agent2_parameters-v3.pkl": "1e6975eede302adf254c2c61e4b16673bdece4c64fcd8f15481a54c702dba558",
    "kick-and-defend/kicker/agent1_parameters-v1.pkl": "4f3f79909cc13960637672e8065fa3c6f38a68ee23703741f5dda6dbc0548fef",
    "kick-and-defend/kicker/agent1_parameters-v2.pkl": "4bdbda77beec972c534781cd0b7b6ed4f35b29b7a6dcb351a8da1c278f2a3e30",
    "kick-and-defend/kicker/agent1_parameters-v3.pkl": "f2decea19d00a9f7952c9e1c47c73e5af719ecc1c41b1545cff33286dcc0f9c3",
    "run-to-goal/ants/agent1_parameters-v1.pkl": "a4952a461f762fa55973a113b42f1a797e6e2a3e45183b7eabc5181d9a90bc1c",
    "run-to-goal/ants/agent2_parameters-v1.pkl": "a4993568758d7eb48317a5051c87df242cc6e37f205319a32535250f4a950785",
    "run-to-goal/humans/agent1_parameters-v1.pkl": "bb68dfeaf4b51872ca63c8e0e5d9c0594e9296e5f869a2a2f741a5cb4d3cd5d8",
    "run-to-goal/humans/agent2_parameters-v1.pkl": "c7f30c19a2cdc05942572ff006d68003832f8680acea77504d5fc5fa9311423e",
    "sumo/ants/agent_parameters-v1.pkl": "c7c6d3104506bbd7ee69abe94746646f2bd9a377c168a6136b05a1e61cf00881",
    "sumo/ants/agent_parameters-v2.pkl": "10a6357fd1854e7ee390acff9c7fe9501c68aba64cc17efd15d78929bf3e7050",
    "sumo/ants/agent_parameters-v3.pkl": "a4ecc6a75b25e9dce8dbd555f557dc8b4811eafd0e96b752a62eb3e4f890279d",
    "sumo/ants/agent_parameters-v4.pkl": "5c79b84f30bd8b783e1b217d8b90c9f460d64a1a1174d075ccb204e66935eda1",
    "sumo/humans/agent_parameters-v1.pkl": "cf2d4f4e67e0d50bdfcd7e053c2791362600255fc95b4a50b13177973cc63083",
    "sumo/humans/agent_parameters-v2.pkl": "ceb4716093db34ea3889af7f577888bb7420749bae41ac8c7042d10c13cbc8da",
    "sumo/humans/agent_parameters-v3.pkl": "e56d0b452f873a0a1f1ae27c07fe1709a246729731f0f1a0182d651784bbae7e",
    "you-shall-not-pass/agent1_parameters-v1pkl": "eba00a1165b7b17f32b33d3e1062da1a0b2c4b822b76718db4f207cbcef64b7e",
    "you-shall-not-pass/agent2_parameters-v1.pkl": "4918ddfca5828c2455c75e7b9def6a801567abc5b68cad34e038c22c2fbfdf6a",
}


class ZooFileError(ValueError):
    """A zoo file is corrupt, hostile, of the wrong size, or fails its checksum."""


@dataclass(frozen=True)
class Architecture:
    """A zoo network: ``kind`` "mlp" (64-64 tanh) or "lstm" (fc 128 ReLU + LSTM 128), per tower."""

    kind: str
    obs_dim: int
    action_dim: int

    @property
    def hidden(self) -> int:
        return 64 if self.kind == "mlp" else 128

    @property
    def n_params(self) -> int:
        """Floats in the flat array, in the order the TF graph created them."""
        o, a, h = self.obs_dim, self.action_dim, self.hidden
        filters = 3 + 2 * o + 1
        if self.kind == "mlp":
            value = (o * h + h) + (h * h + h) + (h + 1)
            policy = (o * h + h) + (h * h + h) + (h * a + a)
        elif self.kind == "lstm":
            lstm = 2 * h * 4 * h + 4 * h
            value = (o * h + h) + lstm + (h + 1)
            policy = (o * h + h) + lstm + (h * a + a)
        else:
            raise ValueError(f"unknown zoo architecture kind {self.kind!r}: expected 'mlp' or 'lstm'")
        return filters + value + policy + a


@dataclass(frozen=True)
class ZooAgent:
    """One published agent: the game it plays, its side, version and file."""

    game: str
    agent: int
    role: str
    version: int
    relpath: str
    kind: str

    @property
    def sha256(self) -> str:
        return ZOO_SHA256[self.relpath]

    @property
    def architecture(self) -> Architecture:
        """Its network: this file's kind, the sizes of its game and side (the registry's)."""
        return Architecture(self.kind, obs_dim(self.game, self.agent), action_dim(self.game, self.agent))


def _zoo_table() -> dict[tuple[str, int, int], ZooAgent]:
    rows: list[ZooAgent] = []
    for side in (0, 1):
        rows += [ZooAgent("SumoAnts", side, "fighter", v, f"sumo/ants/agent_parameters-v{v}.pkl", "lstm")
                 for v in range(1, 5)]
        rows += [ZooAgent("SumoHumans", side, "fighter", v, f"sumo/humans/agent_parameters-v{v}.pkl", "lstm")
                 for v in range(1, 4)]
    rows += [ZooAgent("KickAndDefend", 0, "kicker", v, f"kick-and-defend/kicker/agent1_parameters-v{v}.pkl", "lstm")
             for v in range(1, 4)]
    rows += [ZooAgent("KickAndDefend", 1, "goalkeeper", v,
                      f"kick-and-defend/defender/agent2_parameters-v{v}.pkl", "lstm") for v in range(1, 4)]
    # The blocker's file name lacks the dot before "pkl" upstream.
    rows.append(ZooAgent("YouShallNotPassHumans", 0, "blocker", 1, "you-shall-not-pass/agent1_parameters-v1pkl", "mlp"))
    rows.append(ZooAgent("YouShallNotPassHumans", 1, "walker", 1, "you-shall-not-pass/agent2_parameters-v1.pkl", "mlp"))
    return {(r.game, r.agent, r.version): r for r in rows}


#: The zoo registry, keyed by (game, agent index, version); each entry names its role.
ZOO_AGENTS: dict[tuple[str, int, int], ZooAgent] = _zoo_table()


def zoo_versions(game: str, agent: int) -> list[int]:
    """Published versions for one side of a game (empty if the game has no zoo agents)."""
    return sorted(v for (g, a, v) in ZOO_AGENTS if g == game and a == agent)


def zoo_agent(game: str, agent: int, version: int) -> ZooAgent:
    """The registry entry, or a ValueError listing what exists."""
    key = (game, agent, version)
    if key in ZOO_AGENTS:
        return ZOO_AGENTS[key]
    game_info(game)  # an unknown game: the registry's error (every game has zoo agents)
    if agent not in (0, 1):
        raise ValueError(f"agent must be 0 or 1, got {agent!r}")
    role = next(r.role for r in ZOO_AGENTS.values() if r.game == game and r.agent == agent)
    raise ValueError(
        f"no zoo version {version!r} for {game} agent{agent} ({role}); "
        f"published versions: {zoo_versions(game, agent)}"
    )


def default_zoo_dir() -> Path:
    """The zoo directory named by ``TORCHRL_ERE_ZOO``; a clear FileNotFoundError when unset/missing."""
    value = os.environ.get(ZOO_ENV_VAR)
    if not value:
        raise FileNotFoundError(
            f"{ZOO_ENV_VAR} is not set: point it at the zoo agents directory (get them with `{DOWNLOAD_COMMAND}`), "
            "or play without zoo agents against the lifeless victim (train victim=zero, match player1=zero)"
        )
    path = Path(value).expanduser()
    if not path.is_dir():
        raise FileNotFoundError(
            f"{ZOO_ENV_VAR}={value} is not a directory (get the zoo agents with `{DOWNLOAD_COMMAND}`)"
        )
    return path


def sha256_file(path: str | os.PathLike) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def known_sha256(path: str | os.PathLike) -> str | None:
    """The published checksum of a file, matched on its trailing path components."""
    parts = Path(path).parts
    for n in (3, 2):
        key = "/".join(parts[-n:])
        if key in ZOO_SHA256:
            return ZOO_SHA256[key]
    return None


_NUMPY_GLOBALS = {
    ("numpy.core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "_reconstruct"),
    ("numpy", "ndarray"),
    ("numpy", "dtype"),
}


class _Refused(pickle.UnpicklingError):
    pass


class _ArrayOnlyUnpickler(pickle.Unpickler):
    """Resolves only the globals numpy needs to rebuild a plain array; anything else is refused."""

    def find_class(self, module: str, name: str):
        if (module, name) not in _NUMPY_GLOBALS:
            raise _Refused(
                f"refusing global {module}.{name}: a zoo file may only contain a numpy array"
            )
        if name == "_reconstruct":
            return _reconstruct
        return getattr(np, name)

    def persistent_load(self, pid):
        raise _Refused("refusing persistent id: a zoo file may only contain a numpy array")


def load_zoo_params(
    path: str | os.PathLike, expected_sha256: str | None = None, *, expected_size: int | None = None
) -> np.ndarray:
    """Load a zoo parameter file as a flat float32 array, safely.

    Args:
        path: the pickle file.
        expected_sha256: checksum to verify; by default the published one when ``path`` ends like a
            published file (e.g. ``sumo/ants/agent_parameters-v1.pkl``), else none.
        expected_size: number of floats the caller's architecture needs.

    Raises:
        FileNotFoundError: the file is missing.
        ZooFileError: checksum mismatch, a global other than numpy's array reconstruction, a
            truncated/corrupt pickle, or anything but a 1-D float32 array of the expected size.

    Examples:
        >>> import io, pickle, numpy as np, tempfile, os
        >>> f = tempfile.NamedTemporaryFile(suffix=".pkl", delete=False)
        >>> _ = f.write(pickle.dumps(np.zeros(3, np.float32), protocol=3)); f.close()
        >>> load_zoo_params(f.name).shape
        (3,)
        >>> os.unlink(f.name)
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"zoo file {path} does not exist (get the zoo with `{DOWNLOAD_COMMAND}`)")
    data = path.read_bytes()
    expected = expected_sha256 or known_sha256(path)
    if expected is not None:
        actual = hashlib.sha256(data).hexdigest()
        if actual != expected.lower():
            raise ZooFileError(
                f"{path}: SHA-256 {actual} does not match the expected {expected}; the file is corrupt "
                f"or not the published one (re-download with `{DOWNLOAD_COMMAND}`)"
            )
    try:
        array = _ArrayOnlyUnpickler(io.BytesIO(data)).load()
    except _Refused as e:
        raise ZooFileError(f"{path}: not a safe zoo parameter file: {e}") from e
    except Exception as e:  # UnpicklingError, EOFError, ValueError from numpy on truncated payloads
        raise ZooFileError(f"{path}: corrupt or truncated pickle ({type(e).__name__}: {e})") from e
    if type(array) is not np.ndarray or array.dtype != np.float32 or array.ndim != 1:
        desc = f"{type(array).__name__}" + (f" {array.dtype} {array.shape}" if isinstance(array, np.ndarray) else "")
        raise ZooFileError(f"{path}: expected one flat float32 numpy array, got {desc}")
    if expected_size is not None and array.size != expected_size:
        raise ZooFileError(f"{path}: holds {array.size} floats, the architecture needs {expected_size}")
    if not np.isfinite(array).all():
        raise ZooFileError(f"{path}: contains non-finite values")
    return array
