"""N MuJoCo simulations of one scene on MJX (JAX): the physics backend for accelerators.

The same interface as :class:`~torchrl_ere.games.physics.Physics` (what the games' rules read), but
all games advance in one compiled call: ``jax.jit(jax.vmap(...))`` over the N games, the frame skip
inside it (``jax.lax.fori_loop`` of ``mjx.step``), then ``mjx.rne_postconstraint`` (so ``cfrc_ext``
holds the contact forces at the final state, as on the C backend) and the contact bookkeeping: which
coded geom pairs penetrate (``dist < 0``) among MJX's fixed set of candidate contacts.

How it differs from the C backend:

- the solver is Newton (MJX has no PGS; the scenes ask for PGS) and MJX computes in float32, so
  trajectories follow C MuJoCo run with Newton within float32 tolerance, not bit for bit;
- a diverged game (qpos, qvel or qacc non-finite or beyond ``mujoco.mjMAXVAL`` at any substep, the
  bounds of MuJoCo's bad-state warnings, or a non-finite ``cfrc_ext``) is flagged in ``unstable``
  but, unlike C MuJoCo, not reset on the spot: it keeps its state until the rules reset the game;
- per-game model edits go through :meth:`set_geom_size`, which batches ``geom_size`` over the games
  (a vmapped model axis) instead of keeping N models;
- ``fields``, ``touching`` and ``unstable`` are torch tensors on the simulation's device, shared
  with JAX's output buffers through DLPack (no copy, no host round trip), replaced by new ones after
  every step and state change; controls come in the same way. The rules run on them as they are
  (``xp`` is torch, :mod:`torchrl_ere.games.arrays`), in MJX's float32;
- ``datas[i]`` is a host ``MjData`` rebuilt from game ``i``'s state (rendering, the single-game
  API): writing to it does not reach the simulation.

JAX is told not to preallocate GPU memory (``XLA_PYTHON_CLIENT_PREALLOCATE=false``, unless set
already) so that torch keeps what it needs, which only works when this module is the first to
import JAX. Compiled steps are kept in JAX's persistent compilation cache under
``~/.cache/torchrl_ere/jax`` (``TORCHRL_ERE_JAX_CACHE`` moves it; empty disables it); compiling a
scene takes minutes on a CPU.
"""

from __future__ import annotations

import copy
import importlib.metadata
import os
from functools import partial

os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

try:
    import jax  # noqa: E402
    import jax.numpy as jnp  # noqa: E402
    from mujoco import mjx  # noqa: E402
except ImportError as err:
    raise ImportError(f'env.physics=mjx needs JAX and MuJoCo MJX: pip install "torchrl_ere[mjx]" ({err})') from err

from torchrl_ere.games.physics import FIELDS  # noqa: E402

_MJX_VERSION = importlib.metadata.version("mujoco-mjx")
if _MJX_VERSION != mujoco.__version__:
    raise ImportError(f"mujoco-mjx {_MJX_VERSION} needs mujoco {_MJX_VERSION}, found mujoco {mujoco.__version__}: "
                      f'pip install "mujoco=={_MJX_VERSION}" (or pip install "torchrl_ere[mjx]")')

#: MjData fields that the JAX implementation keeps in ``Data._impl``.
_IMPL_FIELDS = ("cinert", "cfrc_ext")


def enable_compilation_cache() -> str | None:
    """Point JAX's persistent compilation cache at ``TORCHRL_ERE_JAX_CACHE`` (default
    ``~/.cache/torchrl_ere/jax``) unless a cache directory is configured already; returns it."""
    if jax.config.jax_compilation_cache_dir:
        return jax.config.jax_compilation_cache_dir
    path = os.environ.get("TORCHRL_ERE_JAX_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "torchrl_ere", "jax"))
    if not path:
        return None
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)
    return path


class MjxPhysics:
    """``num_games`` simulations of ``model`` on MJX (the arguments of
    :class:`~torchrl_ere.games.physics.Physics`; ``threads`` is accepted and unused: XLA spreads the
    work itself).

    Keyword Args:
        device: the JAX device (default: JAX's default device).

    Attributes:
        models: per game, a host ``MjModel`` with that game's :meth:`set_geom_size` edits (a copy
            made on access once its model differs from the shared template); read them, do not edit.
        datas: per game, a host ``MjData`` rebuilt from its current state on access.
        fields, touching, unstable: as :class:`~torchrl_ere.games.physics.Physics` has them, as
            torch tensors on ``device`` (see the module's notes).
        jax_device: the JAX device the games run on.
        xp, device, dtype: torch, the torch device of ``jax_device``, and MJX's float dtype.
    """

    xp = torch

    def __init__(self, model: mujoco.MjModel, num_games: int, *, threads: int = 1, per_game_models: bool = False,
                 contact_code: np.ndarray | None = None, contact_pairs: tuple[int, ...] = (),
                 device: jax.Device | None = None):
        if int(num_games) < 1 or int(num_games) != num_games:
            raise ValueError(f"num_games must be a positive integer, got {num_games!r}")
        if int(threads) < 1 or int(threads) != threads:
            raise ValueError(f"threads must be a positive integer, got {threads!r}")
        enable_compilation_cache()
        self.num_games, self.threads = int(num_games), 1
        self.model = copy.copy(model)
        self.model.opt.solver = mujoco.mjtSolver.mjSOL_NEWTON
        self.jax_device = device or jax.devices()[0]
        self._mx = mjx.put_model(self.model, device=self.jax_device, impl="jax")
        code = np.zeros(model.ngeom, np.int64) if contact_code is None else np.asarray(contact_code, np.int64)
        if code.shape != (model.ngeom,):
            raise ValueError(f"contact_code must have shape ({model.ngeom},), got {code.shape}")
        self._code = jax.device_put(code.astype(np.int32), self.jax_device)
        self._pairs = jax.device_put(np.asarray(contact_pairs, np.int32), self.jax_device)
        # per-game geom sizes [N, ngeom, 3] (host copy, the device copy is refreshed when edited)
        self._geom_size = np.repeat(model.geom_size[None], self.num_games, 0) if per_game_models else None
        self._geom_size_dev = None if self._geom_size is None else jax.device_put(self._geom_size, self.jax_device)
        self._host_models: dict[int, mujoco.MjModel] = {}  # per edited game, made on first access
        self._data0 = mjx.make_data(self._mx, device=self.jax_device)
        self._float = np.dtype(self._data0.qpos.dtype)  # float32 unless JAX runs with jax_enable_x64
        self.dtype = getattr(torch, self._float.name)
        self.device = torch.device("cpu") if self.jax_device.platform == "cpu" else torch.device("cuda", self.jax_device.id)
        self._data = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (self.num_games, *x.shape)), self._data0)
        host = mujoco.MjData(model)
        self._shapes = {name: getattr(host, name).shape for name in FIELDS}
        self.fields = {name: torch.zeros((self.num_games, *shape), dtype=self.dtype, device=self.device)
                       for name, shape in self._shapes.items()}
        self.touching = torch.zeros((self.num_games, len(contact_pairs)), dtype=torch.bool, device=self.device)
        self.unstable = torch.zeros(self.num_games, dtype=torch.bool, device=self.device)
        self.models = _GameModels(self)
        self.datas = _GameDatas(self)

    # -- the Physics interface ---------------------------------------------------------------------
    def step(self, ctrl: torch.Tensor, nstep: int) -> None:
        """Set every game's controls ``ctrl`` ``[N, nu]`` (a tensor on ``device``, or host numpy) and
        advance all games ``nstep`` substeps."""
        if isinstance(ctrl, torch.Tensor):
            ctrl = jnp.from_dlpack(ctrl.to(self.dtype).contiguous())
        else:
            ctrl = jax.device_put(np.asarray(ctrl, self._float), self.jax_device)
        self._data, out, touching, bad = _step_games(self._mx, self._geom_size_dev, self._code, self._pairs,
                                                 self._data, ctrl, nstep=int(nstep))
        self._publish(out)
        self.touching = torch.from_dlpack(touching)
        self.unstable = torch.from_dlpack(bad) | ~self.fields["cfrc_ext"].reshape(self.num_games, -1).isfinite().all(1)

    def reset_state(self, games: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Start ``games`` (indices) from the model's initial data with ``qpos`` ``[M, nq]`` / ``qvel`` ``[M, nv]``."""
        self._set(games, qpos, qvel, fresh=True)

    def set_state(self, games: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Overwrite positions and velocities of ``games`` and recompute everything the rules read."""
        self._set(games, qpos, qvel, fresh=False)

    def set_geom_size(self, games: np.ndarray, geom: int, column: int, values: np.ndarray) -> None:
        """Set ``geom_size[geom, column]`` of each of ``games``' models to ``values`` ``[M]`` (only with
        ``per_game_models``; the new size holds from the next step or state change)."""
        if self._geom_size is None:
            raise RuntimeError("set_geom_size needs per_game_models=True")
        games = np.asarray(games, np.int64)
        self._geom_size[games, geom, column] = values
        for i in games.tolist():
            self._host_models.pop(i, None)
        self._geom_size_dev = jax.device_put(self._geom_size, self.jax_device)

    def close(self) -> None:
        self._data = None  # frees the device buffers (the compiled functions stay cached for the next scene)

    def _set(self, games: np.ndarray, qpos: np.ndarray, qvel: np.ndarray, fresh: bool) -> None:
        games = np.asarray(games, np.int64).reshape(-1)
        if not len(games):
            return
        selected = np.zeros(self.num_games, bool)
        selected[games] = True
        full_qpos = np.zeros((self.num_games, self.model.nq), self._float)
        full_qvel = np.zeros((self.num_games, self.model.nv), self._float)
        full_qpos[games], full_qvel[games] = qpos, qvel
        put = partial(jax.device_put, device=self.jax_device)
        self._data, out, _ = _set_games(self._mx, self._geom_size_dev, self._data0, self._code, self._pairs,
                                        put(np.asarray(fresh)), self._data, put(selected), put(full_qpos),
                                        put(full_qvel))
        self._publish(out)  # touching stays the last step's, as on the C backend

    def _publish(self, out: dict) -> None:
        """The compiled call's fields (every game's) as the new ``fields``: DLPack views, no copy."""
        self.fields = {name: torch.from_dlpack(out[name]).reshape(self.num_games, *shape)
                       for name, shape in self._shapes.items()}

    def _host_model(self, game: int) -> mujoco.MjModel:
        if self._geom_size is None or np.array_equal(self._geom_size[game], self.model.geom_size):
            return self.model
        if game not in self._host_models:
            m = self._host_models[game] = copy.copy(self.model)
            m.geom_size[:] = self._geom_size[game]
        return self._host_models[game]

    def _host_data(self, game: int) -> mujoco.MjData:
        m = self._host_model(game)
        d = mujoco.MjData(m)
        d.qpos[:] = self.fields["qpos"][game].cpu().numpy()
        d.qvel[:] = self.fields["qvel"][game].cpu().numpy()
        mujoco.mj_forward(m, d)
        mujoco.mj_rnePostConstraint(m, d)
        return d


# -- the compiled functions: one game's update, vmapped over the games (the model's geom_size too
# when it is given per game); jitted once per process and scene, shared by every MjxPhysics ---------
def _with_sizes(m: mjx.Model, geom_size: jax.Array | None) -> mjx.Model:
    return m if geom_size is None else m.replace(geom_size=geom_size)


def _outputs(d: mjx.Data, code: jax.Array, pairs: jax.Array) -> tuple[dict, jax.Array]:
    """The fields the rules read and the ``[len(pairs)]`` touching flags of one game."""
    out = {name: getattr(d._impl if name in _IMPL_FIELDS else d, name) for name in FIELDS}
    contact = d._impl.contact
    products = code[contact.geom[:, 0]] * code[contact.geom[:, 1]]
    touching = ((products[:, None] == pairs) & (contact.dist < 0)[:, None]).any(axis=0)
    return out, touching


def _diverged(d: mjx.Data) -> jax.Array:
    """Whether qpos, qvel or qacc is non-finite or beyond MuJoCo's bad-state bound."""
    return jnp.stack([(~jnp.isfinite(x) | (jnp.abs(x) > mujoco.mjMAXVAL)).any() for x in (d.qpos, d.qvel, d.qacc)]).any()


def _step_one(m, geom_size, code, pairs, d, ctrl, nstep: int):
    m = _with_sizes(m, geom_size)

    def substep(_, carry):
        d, bad = carry
        d = mjx.step(m, d)
        return d, bad | _diverged(d)

    d, bad = jax.lax.fori_loop(0, nstep, substep, (d.replace(ctrl=ctrl), jnp.zeros((), bool)))
    d = mjx.rne_postconstraint(m, d)
    return d, *_outputs(d, code, pairs), bad


def _step_batch(m, geom_size, code, pairs, d, ctrl, *, nstep: int):
    """All games: ``(data, fields, touching [N, P], diverged [N])`` after ``nstep`` substeps."""
    axis = None if geom_size is None else 0
    return jax.vmap(partial(_step_one, nstep=nstep), in_axes=(None, axis, None, None, 0, 0))(
        m, geom_size, code, pairs, d, ctrl)


# No buffer donation: torch holds DLPack views of the outputs, which JAX must not reuse.
_step_games = jax.jit(_step_batch, static_argnames="nstep")


def _set_one(m, geom_size, data0, code, pairs, fresh, d, selected, qpos, qvel):
    """Game ``d``, if ``selected``, with positions ``qpos`` and velocities ``qvel`` (starting from
    the initial data ``data0`` when ``fresh``) and everything the rules read recomputed."""
    m = _with_sizes(m, geom_size)
    new = jax.tree_util.tree_map(lambda a, b: jnp.where(fresh, a, b), data0, d)
    new = mjx.rne_postconstraint(m, mjx.forward(m, new.replace(qpos=qpos, qvel=qvel)))
    new = new.replace(qpos=qpos)  # MJX's kinematics normalised its quaternions; C MuJoCo keeps qpos as set
    new = jax.tree_util.tree_map(lambda a, b: jnp.where(selected, a, b), new, d)
    return new, *_outputs(new, code, pairs)


@jax.jit
def _set_games(m, geom_size, data0, code, pairs, fresh, d, selected, qpos, qvel):
    """All games: ``(data, fields, touching [N, P])``, the ``selected`` ones set (see :func:`_set_one`)."""
    axis = None if geom_size is None else 0
    return jax.vmap(_set_one, in_axes=(None, axis, None, None, None, None, 0, 0, 0, 0))(
        m, geom_size, data0, code, pairs, fresh, d, selected, qpos, qvel)


class _GameModels:
    """``physics.models[i]``: game ``i``'s host model (see :class:`MjxPhysics`)."""

    def __init__(self, physics: MjxPhysics):
        self._physics = physics

    def __len__(self) -> int:
        return self._physics.num_games

    def __getitem__(self, game: int) -> mujoco.MjModel:
        return self._physics._host_model(_index(game, len(self)))


class _GameDatas(_GameModels):
    """``physics.datas[i]``: a host ``MjData`` rebuilt from game ``i``'s state (read only in effect)."""

    def __getitem__(self, game: int) -> mujoco.MjData:
        return self._physics._host_data(_index(game, len(self)))


def _index(game: int, n: int) -> int:
    if not -n <= int(game) < n:
        raise IndexError(f"game {game} out of range for {n} games")
    return int(game) % n
