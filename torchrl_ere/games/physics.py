"""N MuJoCo simulations of one scene, stepped together on a thread pool (numpy and MuJoCo only).

Each game owns an ``MjData`` (and, when the rules edit the model per game as Sumo's ring radius does,
its own ``MjModel`` copy). A step writes every game's controls, runs ``mj_step`` for the frame skip
and ``mj_rnePostConstraint`` (so ``cfrc_ext`` holds the contact forces at the final state, games.md),
then copies the fields the rules read into ``[N, ...]`` buffers and records which coded geom pairs
penetrate. ``mj_step`` releases the GIL, so ``threads`` workers (the calling thread and ``threads - 1``
pool threads) run in parallel, each taking the next unstepped game until none is left: games whose
physics costs more (contacts, solver iterations) do not leave the other workers idle behind a fixed
split. Every game runs exactly the calls a lone game would, so results are bit for bit the same for
any ``N``, any ``threads`` and any order in which the workers happen to take the games.

``mujoco.batch`` was not used: it does not run ``mj_rnePostConstraint`` after the last substep and
keeps ``d.contact`` out of reach, so its trajectories and contact bookkeeping would differ from a
lone ``mj_step``.

Examples:
    >>> import mujoco, numpy as np
    >>> m = mujoco.MjModel.from_xml_string(
    ...     "<mujoco><worldbody><body><freejoint/><geom size='.1'/></body></worldbody></mujoco>")
    >>> sims = Physics(m, 3, threads=2)
    >>> sims.reset_state(np.arange(3), np.tile(m.qpos0, (3, 1)), np.zeros((3, m.nv)))
    >>> sims.step(np.zeros((3, 0)), nstep=5)
    >>> sims.fields["qpos"].shape, bool((sims.fields["qpos"][:, 2] < 0).all())
    ((3, 7), True)
    >>> sims.close()
"""

from __future__ import annotations

import copy
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np

#: MjData fields copied into the ``[N, ...]`` buffers after every step and state change.
FIELDS = ("qpos", "qvel", "cinert", "cvel", "qfrc_actuator", "cfrc_ext", "xmat", "subtree_com")
#: MuJoCo's warnings of a diverged simulation (it resets that MjData to the model's initial state when raised).
UNSTABLE_WARNINGS = (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
                     mujoco.mjtWarning.mjWARN_BADQACC)


class Physics:
    """``num_games`` simulations of ``model``.

    Args:
        model: the compiled scene.
        num_games: how many simulations.

    Keyword Args:
        threads: worker threads (1: step in the calling thread).
        per_game_models: give each game its own copy of ``model`` (for rules that edit it per game).
        contact_code: ``[ngeom]`` int code of each geom (0 for uncoded ones).
        contact_pairs: code products to watch: ``touching[:, j]`` is True when, after the step, some
            contact with ``dist < 0`` joins two geoms whose codes multiply to ``contact_pairs[j]``.

    Attributes:
        xp, device, dtype: the array module of ``fields`` (numpy), their device and float dtype: what
            the rules compute with (:mod:`torchrl_ere.games.arrays`).
        models, datas: per game (``models`` entries are one shared object unless ``per_game_models``).
        fields: name -> ``[N, ...]`` float64 copy of that MjData field (names in :data:`FIELDS`).
        touching: ``[N, len(contact_pairs)]`` bool, from the last :meth:`step`.
        unstable: ``[N]`` bool, from the last :meth:`step`: the simulation diverged (a MuJoCo
            :data:`UNSTABLE_WARNINGS` warning, after which MuJoCo has reset its data, or a non-finite
            field). The game's rules decide what that does to the episode.
        cpu_seconds: CPU time spent in ``mj_step`` and ``mj_rnePostConstraint`` by :meth:`step` so far,
            summed over the worker threads (each thread's own CPU clock: waiting for the GIL is not
            physics). ``cpu_seconds / threads`` is the wall time the physics needs when no thread waits,
            the speed reference of record (training logs it per iteration as ``time/physics``).
    """

    xp, device, dtype = np, "cpu", np.float64

    def __init__(self, model: mujoco.MjModel, num_games: int, *, threads: int = 1, per_game_models: bool = False,
                 contact_code: np.ndarray | None = None, contact_pairs: tuple[int, ...] = ()):
        if int(num_games) < 1 or int(num_games) != num_games:
            raise ValueError(f"num_games must be a positive integer, got {num_games!r}")
        if int(threads) < 1 or int(threads) != threads:
            raise ValueError(f"threads must be a positive integer, got {threads!r}")
        self.num_games, self.threads = int(num_games), min(int(threads), int(num_games))
        self.models = [copy.copy(model) if per_game_models and i else model for i in range(self.num_games)]
        self.datas = [mujoco.MjData(m) for m in self.models]
        self.fields = {name: np.zeros((self.num_games, *getattr(self.datas[0], name).shape)) for name in FIELDS}
        self.ctrl = np.zeros((self.num_games, model.nu))
        code = np.zeros(model.ngeom, np.int64) if contact_code is None else np.asarray(contact_code, np.int64)
        if code.shape != (model.ngeom,):
            raise ValueError(f"contact_code must have shape ({model.ngeom},), got {code.shape}")
        self._code = code
        self._pairs = np.asarray(contact_pairs, np.int64)
        self.touching = np.zeros((self.num_games, len(self._pairs)), bool)
        self.unstable = np.zeros(self.num_games, bool)
        # (destination row, source array) per game, made once: MjData buffers never move
        self._copies = [[(self.fields[name][i], getattr(d, name).reshape(self.fields[name].shape[1:]))
                         for name in FIELDS] for i, d in enumerate(self.datas)]
        self._ctrl_views = [d.ctrl for d in self.datas]
        # live views of each data's unstable-warning counters (reading them is ~10x cheaper than indexing d.warning)
        self._warning_stats = [[d.warning[int(w)] for w in UNSTABLE_WARNINGS] for d in self.datas]
        self._pool = ThreadPoolExecutor(self.threads - 1, "physics") if self.threads > 1 else None
        self.cpu_seconds = 0.0
        self._clock_lock = threading.Lock()

    def step(self, ctrl: np.ndarray, nstep: int) -> None:
        """Set every game's controls ``ctrl`` ``[N, nu]`` and advance all games ``nstep`` substeps."""
        np.copyto(self.ctrl, ctrl)
        games = iter(range(self.num_games))  # shared by the workers; next() is atomic under the GIL
        helpers = [] if self._pool is None else [self._pool.submit(self._advance, games, nstep)
                                                 for _ in range(self.threads - 1)]
        self._advance(games, nstep)
        for future in helpers:
            future.result()
        self._check_finite()

    def _advance(self, games, nstep: int) -> None:
        """Step games taken one at a time from the shared iterator ``games`` until it is exhausted."""
        clock, spent = time.thread_time, 0.0
        for i in games:
            m, d = self.models[i], self.datas[i]
            self._ctrl_views[i][:] = self.ctrl[i]
            stats = self._warning_stats[i]
            warned = sum(stat.number for stat in stats)
            start = clock()
            mujoco.mj_step(m, d, nstep)
            mujoco.mj_rnePostConstraint(m, d)  # sets no warning: the count below is mj_step's
            spent += clock() - start
            self.unstable[i] = sum(stat.number for stat in stats) > warned
            self._gather(i)
            if len(self._pairs):
                self.touching[i] = self._touching(d)
        with self._clock_lock:
            self.cpu_seconds += spent

    def _check_finite(self) -> None:
        for name in ("qpos", "qvel", "cfrc_ext"):
            self.unstable |= ~np.isfinite(self.fields[name].reshape(self.num_games, -1)).all(axis=1)

    def _gather(self, i: int) -> None:
        for dst, src in self._copies[i]:
            np.copyto(dst, src)

    def _touching(self, d: mujoco.MjData) -> np.ndarray | bool:
        if d.ncon == 0:
            return False
        contact = d.contact
        codes = self._code[contact.geom]
        products = (codes[:, 0] * codes[:, 1])[contact.dist < 0]
        return (products[:, None] == self._pairs).any(axis=0)

    def reset_state(self, games: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Reset the data of ``games`` (indices) and set their ``qpos`` ``[M, nq]`` / ``qvel`` ``[M, nv]``."""
        for i in games:
            mujoco.mj_resetData(self.models[i], self.datas[i])
        self.set_state(games, qpos, qvel)

    def set_state(self, games: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Overwrite positions and velocities of ``games`` and recompute everything the rules read."""
        for row, i in enumerate(games):
            m, d = self.models[i], self.datas[i]
            d.qpos[:] = qpos[row]
            d.qvel[:] = qvel[row]
            mujoco.mj_forward(m, d)
            mujoco.mj_rnePostConstraint(m, d)
            self._gather(i)

    def set_geom_size(self, games: np.ndarray, geom: int, column: int, values: np.ndarray) -> None:
        """Set ``geom_size[geom, column]`` of each of ``games``' models to ``values`` ``[M]`` (the rules'
        per-game model edit; needs ``per_game_models``)."""
        for i, value in zip(games, values):
            self.models[i].geom_size[geom, column] = value

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

