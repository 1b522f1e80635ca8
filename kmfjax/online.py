"""One robot in a real loop: a registered controller called one step at a time, NumPy in and out.

The engine runs a controller's pure ``init``/``step`` (``kmfjax.control.registry``) under ``vmap`` and
``lax.scan`` against an MJX plant. ``OnlineController`` runs the same two functions for a single robot
whose poses come from elsewhere (a tracker, another simulator): no second implementation.

::

    ctrl = kmfjax.online.OnlineController(KMFConfig(discovery="probe"), n_points=3, n_actuators=9)
    while not ctrl.done:
        poses = tracker.read()                                # (3, 7): x y z, then w x y z
        b = ctrl.step(poses, targets, format="pose", quat_order="wxyz")
        arm.move_by(b)                                        # (9,) joint increments, rad

**Pose formats** (``format``; the same for the poses and the targets of a call):

- ``"dq"``: ``(n, 8)`` unit dual quaternions, real part ``w x y z`` first (``kmfjax.dq``);
- ``"pose"``: ``(n, 7)`` position (m) then a unit quaternion; ``quat_order`` must be given,
  ``"wxyz"`` (MuJoCo, DQ Robotics) or ``"xyzw"`` (ROS, SciPy);
- ``"matrix"``: ``(n, 4, 4)`` homogeneous transforms (rotation, then translation in m).

Units: metres and radians; the commands ``b (m,)`` are joint increments (rad, or m for a
prismatic joint). A point the tracker lost this frame is a row of NaN (every format): the
controller holds it as in the engine's dropout rule (``kmfjax.control.termination``). A pose of the
wrong shape, a non-finite value beside finite ones, a quaternion whose norm is not 1 within
``UNIT_TOL`` or a matrix that is not a rotation fails with a message naming the row.

The step is compiled once per process for a configuration and size, on the first call
(``jax.jit``, the configuration's numbers as constants), and shared by every ``OnlineController`` with
those settings; later calls only run it. ``state`` is the controller's state (a pytree of arrays,
e.g. KMF's ``KMFState`` with its memory); ``save``/``load`` write it to and read it from a
``.npz`` file, so an arm's learned memory survives a restart; ``reset(keep_memory=True)``
starts a new reach with the memory kept.
"""

from __future__ import annotations

import dataclasses
import functools
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from kmfjax.control.episode import DONE, PHASES, REASONS, EpisodeSettings
from kmfjax.control.bookkeeping import episode_step, start_tracking
from kmfjax.control.registry import build, needs_model, needs_S, spec_of
from kmfjax.engine.jax_settings import matmul_precision as precision

__all__ = ["OnlineController", "to_dq", "FORMATS", "QUAT_ORDERS", "UNIT_TOL"]

FORMATS = ("dq", "pose", "matrix")
QUAT_ORDERS = ("wxyz", "xyzw")
#: How far from 1 a quaternion's norm (or from orthonormal a rotation matrix) may be.
UNIT_TOL = 1e-3


def _pose_dq(t: np.ndarray, r: np.ndarray) -> np.ndarray:
    """``(n, 8)`` unit DQs ``[r, 1/2 (0, t) r]`` from positions ``t (n, 3)`` and unit quaternions ``r (n, 4)``
    (``[w, x, y, z]``), on the host in float64 (the engine's ``kmfjax.dq`` layout)."""
    w, v = r[:, :1], r[:, 1:]
    dual_w = -np.sum(t * v, axis=1, keepdims=True)
    dual_v = w * t + np.cross(t, v)
    return np.concatenate([r, 0.5 * dual_w, 0.5 * dual_v], axis=1)


def _matrix_dq(t: np.ndarray, R: np.ndarray) -> np.ndarray:
    """``(n, 8)`` unit DQs from positions ``t (n, 3)`` and rotation matrices ``R (n, 3, 3)`` (C MuJoCo's
    ``mju_mat2Quat`` for the quaternion)."""
    import mujoco

    quat = np.empty((len(t), 4))
    for i in range(len(t)):
        mujoco.mju_mat2Quat(quat[i], np.ascontiguousarray(R[i], dtype=np.float64).reshape(9))
    return _pose_dq(t, quat)


def _check_rows(x: np.ndarray, what: str, n: int | None, row_shape: tuple, fmt: str) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 1 + len(row_shape) or x.shape[1:] != row_shape or (n is not None and x.shape[0] != n):
        want = f"({n if n is not None else 'n'}, {', '.join(map(str, row_shape))})"
        raise ValueError(f"{what}: format={fmt!r} needs shape {want}, got {x.shape}")
    return x


def to_dq(poses, format: str = "dq", quat_order: str | None = None, n: int | None = None,
          what: str = "poses") -> np.ndarray:
    """``poses`` in ``format`` as ``(n, 8)`` unit DQs (float64); rows of NaN stay NaN (a lost marker).

    ``n``: the number of rows expected (``None``: any). Raises ``ValueError`` on a bad shape, a
    partly non-finite row, a non-unit quaternion or a matrix that is not a rigid transform.
    """
    if format not in FORMATS:
        raise ValueError(f"format must be one of {FORMATS}, got {format!r}")
    if format == "pose" and quat_order not in QUAT_ORDERS:
        raise ValueError(f"format='pose' needs quat_order='wxyz' or 'xyzw' (the quaternion's order "
                         f"after the position), got {quat_order!r}")
    row_shape = {"dq": (8,), "pose": (7,), "matrix": (4, 4)}[format]
    x = _check_rows(poses, what, n, row_shape, format)
    flat = x.reshape(len(x), -1)
    lost = np.all(np.isnan(flat), axis=1)
    bad = ~lost & ~np.all(np.isfinite(flat), axis=1)
    if bad.any():
        raise ValueError(f"{what}[{int(np.flatnonzero(bad)[0])}] is partly non-finite: a lost marker is a whole "
                         f"row of NaN, anything else must be finite")
    ok = ~lost
    if format == "dq":
        real = x[:, :4]
        norm = np.linalg.norm(real, axis=1)
        _unit(norm, ok, what, "the DQ's real part (a quaternion)")
        dot = np.abs(np.sum(real * x[:, 4:], axis=1))
        wrong = ok & (dot > UNIT_TOL)
        if wrong.any():
            i = int(np.flatnonzero(wrong)[0])
            raise ValueError(f"{what}[{i}] is not a unit DQ: real . dual = {dot[i]:.3g} (must be 0)")
        return np.where(ok[:, None], x, np.nan)
    if format == "pose":
        t = x[:, :3]
        q = x[:, 3:] if quat_order == "wxyz" else np.concatenate([x[:, 6:7], x[:, 3:6]], axis=1)
        _unit(np.linalg.norm(q, axis=1), ok, what, f"the quaternion ({quat_order})")
    else:
        R, t = x[:, :3, :3], x[:, :3, 3]
        err = np.abs(np.einsum("nji,njk->nik", R, R) - np.eye(3)).max(axis=(1, 2))
        det = np.linalg.det(np.where(ok[:, None, None], R, np.eye(3)))
        row = np.abs(x[:, 3] - [0.0, 0.0, 0.0, 1.0]).max(axis=1)
        wrong = ok & ((err > UNIT_TOL) | (det < 0) | (row > UNIT_TOL))
        if wrong.any():
            i = int(np.flatnonzero(wrong)[0])
            raise ValueError(f"{what}[{i}] is not a rigid transform: its 3x3 block must be a rotation "
                             f"(|R^T R - I| = {err[i]:.3g}, det = {det[i]:.3g}) and its last row 0 0 0 1")
        return np.where(ok[:, None], _matrix_dq(np.where(ok[:, None], t, 0.0),
                                                        np.where(ok[:, None, None], R, np.eye(3))), np.nan)
    q = np.where(ok[:, None], q, [1.0, 0.0, 0.0, 0.0])
    q = q / np.linalg.norm(q, axis=1, keepdims=True)
    return np.where(ok[:, None], _pose_dq(np.where(ok[:, None], t, 0.0), q), np.nan)


def _unit(norm, ok, what, name):
    wrong = ok & (np.abs(norm - 1.0) > UNIT_TOL)
    if wrong.any():
        i = int(np.flatnonzero(wrong)[0])
        raise ValueError(f"{what}[{i}]: {name} has norm {norm[i]:.6g}, not 1 (within {UNIT_TOL:g}); "
                         f"give unit quaternions")


class OnlineController:
    """A registered controller (KMF, Broyden, one of your own) for one robot, one step at a time.

    Args:
      config: the controller's settings, e.g. ``KMFConfig(discovery="probe")``. A controller that
        needs the robot's model (``dls``) is refused: a real loop has none to give.
      n_points, n_actuators: tracked points and actuated joints.
      S: ``(n_points, n_actuators)`` which joints move which point (1/0), for a controller that
        needs it (KMF with ``discovery="oracle"``); ``None`` with ``discovery="probe"``.
      key: an int seed or a ``jax.random`` key (KMF's dither and probes).
      tracker_noise: ``(position std m, rotation std rad)`` of the tracker, used by the shared
        termination (``kmfjax.control.termination``).
      settles: ``True`` if the servos take time to reach a command (the termination then waits).
      dtype: the controller's arithmetic (float64 needs JAX's x64 mode).
      tracking: the targets move (a path, one target per call: give each call the pose the robot should
        reach by the next frame): the controller never stops on success, only at its budget
        (``kmfjax.control.bookkeeping.Status.tracking``), as in the engine's tracking episodes.
      matmul_precision: how float32 matrix products are traced, as the engine's
        ``EngineConfig.matmul_precision``: ``"highest"`` (default) computes them in float32 on every
        platform; ``"default"`` leaves JAX's choice (TensorFloat-32 on recent NVIDIA GPUs).
      episode: the episode's settings (``kmfjax.EpisodeSettings``: the success threshold ``sigma``, the step
        ``budget`` and the ``confirm`` frames), as the engine's ``run_episodes``'s ``episode``.
    """

    def __init__(self, config, n_points: int, n_actuators: int, S=None, *, key=0, tracker_noise=(0.0, 0.0),
                 settles: bool = False, dtype=jnp.float32, tracking: bool = False,
                 matmul_precision: str = "highest", episode: EpisodeSettings = EpisodeSettings()):
        if matmul_precision not in ("highest", "default"):
            raise ValueError(f"matmul_precision must be 'highest' or 'default', got {matmul_precision!r}")
        self.matmul_precision = matmul_precision
        self.config = config
        self.episode = episode
        self.name = spec_of(config).name
        if needs_model(config):
            raise ValueError(f"controller {self.name!r} needs the robot's model (a model-based oracle); "
                             f"kmfjax.online runs model-free controllers only")
        self.n_points, self.n_actuators = int(n_points), int(n_actuators)
        if self.n_points < 1 or self.n_actuators < 1:
            raise ValueError(f"n_points and n_actuators must be >= 1, got {n_points} and {n_actuators}")
        self.dtype = jnp.dtype(dtype)
        if self.dtype == jnp.float64 and not jax.config.jax_enable_x64:
            raise ValueError("dtype=float64 needs JAX's x64 mode (jax.config.update('jax_enable_x64', True))")
        shape = (self.n_points, self.n_actuators)
        if needs_S(config):
            if S is None:
                raise ValueError(f"controller {self.name!r} needs S {shape} (which joints move which point); "
                                 f"give it, or let KMF find it with discovery='probe'")
            S = np.asarray(S, np.float64)
            if S.shape != shape:
                raise ValueError(f"S must have shape {shape}, got {S.shape}")
        self._S = jnp.asarray(np.zeros(shape) if S is None else S, self.dtype)
        self._key = jax.random.key(key) if isinstance(key, (int, np.integer)) else key
        self._noise = jnp.asarray(tracker_noise, self.dtype)
        if self._noise.shape != (2,):
            raise ValueError(f"tracker_noise must be (position std, rotation std), got {tracker_noise!r}")
        self._settles = bool(settles)
        self.tracking = bool(tracking)
        self._init, self._step = _programs(config, episode, self.n_points, self.n_actuators, self._settles)
        self.steps = 0
        self.info: dict = {}
        self.reset()

    # -- the loop -----------------------------------------------------------------------------
    def reset(self, key=None, keep_memory: bool = False) -> None:
        """A new reach from a fresh state (``key``: a new seed or key; default the constructor's).

        ``keep_memory``: keep the state's ``memory`` (KMF's remembered displacements)."""
        if key is not None:
            self._key = jax.random.key(key) if isinstance(key, (int, np.integer)) else key
        with precision(self.matmul_precision):  # traced (once) at the setting, as the engine's programs are
            fresh = self._init(self._key, self._S, self._noise)
        if self.tracking:
            fresh = start_tracking(fresh)
        if keep_memory:
            if not hasattr(fresh, "memory"):
                raise TypeError(f"controller {self.name!r} keeps no memory")
            fresh = dataclasses.replace(fresh, memory=self.state.memory)
        self.state = fresh
        self.steps = 0
        self.info = {}

    def step(self, poses, targets, *, format: str = "dq", quat_order: str | None = None) -> np.ndarray:
        """The joint increment ``b (n_actuators,)`` to send, given this frame's ``poses`` of the tracked
        points and their ``targets`` (both ``n_points`` rows in ``format``). Zeros once ``done``."""
        obs = to_dq(poses, format, quat_order, self.n_points, "poses")
        tg = to_dq(targets, format, quat_order, self.n_points, "targets")
        if np.isnan(tg).any():
            raise ValueError("targets must be finite (a NaN row means a lost marker, which only poses may have)")
        with precision(self.matmul_precision):
            self.state, b, info = self._step(self.state, jnp.asarray(obs, self.dtype), jnp.asarray(tg, self.dtype))
        self.steps += 1
        self.info = info
        return np.asarray(b)

    # -- what it says -------------------------------------------------------------------------
    @property
    def phase(self) -> str:
        """``"discovery"``, ``"exploration"``, ``"exploitation"``, ``"hold"`` or ``"done"``."""
        return PHASES[int(self.state.status.phase)]

    @property
    def done(self) -> bool:
        return int(self.state.status.phase) == DONE

    @property
    def success(self) -> bool:
        """Stopped because the targets were reached (as the tracker saw them)."""
        return bool(self.state.status.success)

    @property
    def reason(self) -> str:
        """Why it stopped (``kmfjax.control.episode.REASONS``): ``"none"`` while running or on success."""
        return REASONS[int(self.state.status.reason)]

    @property
    def S(self) -> np.ndarray:
        """The assignment the controller uses (given, or found by its discovery probes)."""
        return np.asarray(getattr(self.state, "S", self._S))

    # -- keeping what it learned ----------------------------------------------------------------
    def _meta(self) -> dict:
        return {"controller": self.name, "config": repr(self.config), "episode": repr(self.episode), "n_points": self.n_points,
                "n_actuators": self.n_actuators, "dtype": self.dtype.name}

    def save(self, path) -> Path:
        """Write the state (memory included) to ``path`` (``.npz``); returns the path written."""
        path = Path(path)
        leaves = jax.tree_util.tree_flatten_with_path(self.state)[0]
        arrays = {f"leaf{i}": np.asarray(jax.random.key_data(x) if _is_key(x) else x)
                  for i, (_, x) in enumerate(leaves)}
        meta = {**self._meta(), "paths": [jax.tree_util.keystr(p) for p, _ in leaves], "steps": self.steps}
        with open(path, "wb") as f:
            np.savez(f, __meta__=np.asarray(json.dumps(meta)), **arrays)
        return path

    def load(self, path) -> None:
        """Read a state written by ``save`` of a controller with the same settings and sizes."""
        with np.load(Path(path), allow_pickle=False) as z:
            meta = json.loads(str(z["__meta__"]))
            arrays = [z[f"leaf{i}"] for i in range(len(meta["paths"]))]
        mine = self._meta()
        for k in mine:
            if meta.get(k) != mine[k]:
                raise ValueError(f"{path}: saved by a controller with {k}={meta.get(k)!r}, this one has {mine[k]!r}")
        leaves, treedef = jax.tree_util.tree_flatten_with_path(self.state)
        if [jax.tree_util.keystr(p) for p, _ in leaves] != meta["paths"]:
            raise ValueError(f"{path}: the saved state's fields differ from this controller's")
        new = []
        for (p, x), a in zip(leaves, arrays):
            if _is_key(x):
                new.append(jax.random.wrap_key_data(jnp.asarray(a), impl=jax.random.key_impl(x)))
                continue
            if a.shape != np.shape(x) or a.dtype != np.asarray(x).dtype:
                raise ValueError(f"{path}: {jax.tree_util.keystr(p)} has shape {a.shape} {a.dtype}, "
                                 f"expected {np.shape(x)} {np.asarray(x).dtype}")
            new.append(jnp.asarray(a))
        self.state = jax.tree_util.tree_unflatten(treedef, new)
        self.steps = int(meta["steps"])


@functools.lru_cache(maxsize=32)
def _programs(config, episode, n: int, m: int, settles: bool):
    """The jitted ``init`` and ``step`` of ``config`` in episodes of ``episode`` for ``n`` points and ``m``
    actuators, shared by every ``OnlineController`` with these settings (one compilation per process, whatever
    the instances)."""
    ctrl = build(config, episode)
    init = jax.jit(lambda key, S, noise: ctrl.init(key, n, m, S, noise, settles))
    step = jax.jit(lambda state, obs, targets: episode_step(ctrl, state, obs, targets, None, episode.budget))
    return init, step


def _is_key(x) -> bool:
    return isinstance(x, jax.Array) and jnp.issubdtype(x.dtype, jax.dtypes.prng_key)
