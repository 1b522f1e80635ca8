"""The KMF controller as a researcher would write it without this engine.

One episode at a time in a Python loop, float64 NumPy, SciPy's SLSQP for the
regression (bounds on the weights, gradients by SciPy's finite differences,
as MATLAB's ``fmincon`` in the paper), C MuJoCo's ``mj_kinematics`` for the
plant. The algorithm of ``kmfjax.control.kmf`` in the paper's form
(``controller=kmf_paper``: free weights, no dither, a fixed step bound, the
fixed discrepancy test; ``combine="fused"``, ``discovery="oracle"``), on the
kinematic plant with an exact tracker: record -> discrepancy check -> termination -> explore
(uniform in ``[-tau, tau]`` on the assigned actuators) or exploit (the ``k``
nearest memories by summed distance, the fused regression of Eq. 29 toward
the intermediate target ``sclerp(q, d_f, min(1, step_size / dq_dist))``,
``b = A_n^T w``).

It exists to make the engine's speed-up honest: the benchmark runs it on the
same targets, and the test suite checks that its success statistics agree
with the engine's within sampling error. It is not vectorised on purpose.
"""

from __future__ import annotations

import dataclasses
import time

import mujoco
import numpy as np
from scipy.optimize import minimize

from .dq import dq_dist, dq_from_mujoco, dq_rel, dqlc, sclerp

__all__ = ["KinematicArm", "fused_regression", "run_episode", "run_episodes"]


class KinematicArm:
    """The kinematic plant on C MuJoCo: commanded joint positions, clipped to the ranges.

    ``robot``: a ``kmfjax.sim.robots.Robot``; ``n_enabled``: the last
    ``n_enabled`` joints move (``None``: all).
    """

    def __init__(self, robot, n_enabled: int | None = None):
        self.model = mujoco.MjModel.from_xml_string(robot.xml) if robot.xml else robot.model
        self.data = mujoco.MjData(self.model)
        self.site_ids = np.asarray(robot.site_ids)
        self.qpos_adr = np.asarray(robot.qpos_adr)
        self.range = np.asarray(robot.joint_range, dtype=float)
        m = len(self.qpos_adr)
        n_enabled = m if n_enabled is None else int(n_enabled)
        self.enabled = np.zeros(m)
        self.enabled[m - n_enabled:] = 1.0
        self.command = np.zeros(m)

    def reset(self, q0) -> None:
        self.data = mujoco.MjData(self.model)
        self.command = np.clip(np.asarray(q0, dtype=float), self.range[:, 0], self.range[:, 1])
        self._kinematics()

    def _kinematics(self) -> None:
        self.data.qpos[self.qpos_adr] = self.command
        mujoco.mj_kinematics(self.model, self.data)

    def observe(self) -> np.ndarray:
        """Control-point poses ``(n, 8)``."""
        return dq_from_mujoco(self.data.site_xpos[self.site_ids], self.data.site_xmat[self.site_ids])

    def actuate(self, b) -> None:
        self.command = np.clip(self.command + np.asarray(b) * self.enabled, self.range[:, 0], self.range[:, 1])
        self._kinematics()


def fused_regression(D, Qs, lo: float, hi: float, x0=None, **options):
    """Eq. 29 by SLSQP: ``min_w sum_i dq_dist(D_i, dqlc(Qs_i, w))`` on the box ``[lo, hi]^k``.

    ``D (n, 8)``, ``Qs (n, k, 8)``. Returns ``(w (k,), value)``. ``options``
    go to SciPy's SLSQP (its defaults otherwise).
    """
    k = Qs.shape[1]
    x0 = np.zeros(k) if x0 is None else np.clip(np.asarray(x0, dtype=float), lo, hi)

    def objective(w):
        return float(np.sum(dq_dist(D, dqlc(Qs, w))))

    res = minimize(objective, x0, method="SLSQP", bounds=[(lo, hi)] * k, options=options or None)
    w = np.clip(res.x, lo, hi)
    return w, objective(w)


@dataclasses.dataclass
class _Memory:
    capacity: int
    n: int
    m: int

    def __post_init__(self):
        self.pose = np.zeros((self.capacity, self.n, 8))
        self.disp = np.zeros((self.capacity, self.n, 8))
        self.act = np.zeros((self.capacity, self.m))
        self.size = 0
        self.head = 0

    def push(self, pose, disp, act):
        self.pose[self.head], self.disp[self.head], self.act[self.head] = pose, disp, act
        self.head = (self.head + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)


def _check(config) -> None:
    if config.combine != "fused" or config.discovery != "oracle":
        raise ValueError("the reference implements combine='fused' with discovery='oracle' (the defaults) only")
    paper = {"weights": "free", "dither": 0.0, "surprise": "fixed", "trust": "fixed", "robust": "none"}
    other = {k: getattr(config, k) for k, v in paper.items() if getattr(config, k) != v}
    if config.n_reexplore not in (None, config.n_explore):
        other["n_reexplore"] = config.n_reexplore
    if other:
        raise ValueError(f"the reference implements the paper's controller (conf/controller/kmf_paper.yaml: "
                         f"{paper}, n_reexplore = n_explore) only, got {other}")


def run_episode(arm: KinematicArm, start_q, targets, S, config, rng: np.random.Generator, episode) -> dict:
    """One episode. ``targets (n, 8)``, ``S (n, m)``; ``config`` a ``KMFConfig``; ``episode`` the episode's
    settings (anything with ``sigma`` and ``budget``, such as ``kmfjax.EpisodeSettings``).

    Returns ``success``, ``steps`` (commands sent), ``explore_steps``,
    ``reason`` (``"none"``, ``"budget"``, ``"numerical"``), ``final_dist (n,)``
    and ``wall_s``.
    """
    _check(config)
    t0 = time.perf_counter()
    targets = np.asarray(targets, dtype=float)
    S = np.asarray(S, dtype=float)
    n, m = S.shape
    reg = config.regression
    arm.reset(start_q)
    mem = _Memory(int(config.capacity), n, m)
    active = (S.sum(axis=0) > 0).astype(float)
    steps = explore_steps = 0
    explore_left = int(config.n_explore)
    last_pose = last_b = predicted = None
    last_exploit = False
    reason = "budget"
    for _ in range(int(episode.budget) + 1):
        obs = arm.observe()
        if last_pose is not None:
            disp = dq_rel(last_pose, obs)
            mem.push(last_pose, disp, last_b)
            if last_exploit and np.any(dq_dist(disp, predicted) > config.discrepancy):
                explore_left = int(config.n_explore)
        if not np.all(np.isfinite(obs)):
            reason = "numerical"
            break
        dist = dq_dist(obs, targets)
        if np.all(dist < episode.sigma):
            reason = "none"
            break
        if steps >= episode.budget:
            break
        if explore_left > 0:
            b = rng.uniform(-config.tau, config.tau, m) * active
            explore_left -= 1
            explore_steps += 1
            last_exploit = False
        else:
            b, predicted = _exploit(config, reg, mem, obs, targets, dist, S)
            last_exploit = True
        if not np.all(np.isfinite(b)):
            reason = "numerical"
            break
        arm.actuate(b)
        steps += 1
        last_pose, last_b = obs, b
    final = dq_dist(arm.observe(), targets)
    return {
        "success": reason == "none",
        "steps": steps,
        "explore_steps": explore_steps,
        "reason": reason,
        "final_dist": final,
        "wall_s": time.perf_counter() - t0,
    }


def _exploit(config, reg, mem: _Memory, obs, targets, dist, S):
    n = obs.shape[0]
    if mem.size == 0:
        ident = np.zeros((n, 8))
        ident[:, 0] = 1.0
        return np.zeros(S.shape[1]), ident
    summed = dq_dist(mem.pose[: mem.size], obs[None]).sum(axis=-1)
    idx = np.argsort(summed, kind="stable")[: int(config.k)]
    t = np.minimum(1.0, config.step_size / np.maximum(dist, 1e-12))
    desired = dq_rel(obs, sclerp(obs, targets, t))
    psi = np.swapaxes(mem.disp[idx], 0, 1)  # (n, k, 8)
    w, _ = fused_regression(desired, psi, reg.w_min, reg.w_max)
    A = mem.act[idx] * S[-1][None, :]
    return A.T @ w, dqlc(psi, w)


def run_episodes(robot, tasks, S, config, seed: int = 0, n_enabled=None, progress=None, *,
                 episode) -> dict[str, np.ndarray]:
    """Episodes one after another. ``tasks``: a ``Task`` (or anything with ``start_q (B, m)`` and
    ``targets (B, n, 8)``); episode ``i`` draws its exploration from ``default_rng([seed, i])``; ``episode``
    as for ``run_episode``.

    Returns arrays with a leading episode axis (``reason`` as strings).
    """
    arm = KinematicArm(robot, n_enabled)
    start_q = np.asarray(tasks.start_q, dtype=float)
    targets = np.asarray(tasks.targets, dtype=float)
    out = []
    for i in range(len(start_q)):
        out.append(run_episode(arm, start_q[i], targets[i], S, config, np.random.default_rng([seed, i]), episode))
        if progress is not None:
            progress(i + 1, len(start_q))
    return {key: np.asarray([o[key] for o in out]) for key in out[0]}
