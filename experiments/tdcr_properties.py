"""Measured properties of a tendon-driven continuum robot (the numbers in conf/robot/tdcr*.yaml).

For ``--samples`` random actuator commands uniform in the task's range (``home +- q_range`` within the
actuators' ranges, as ``task=random`` draws them), in C MuJoCo (float64):

- workspace: the spread of the tip (the last control point): its distance from the home tip position
  and the angle between its orientation and home's (median and max), and the bounding box;
- settle: physics steps (and seconds) until every joint is slower than ``--tol`` rad/s, from home to
  the command, and for a controller-sized step (``--step`` on every actuator, random sign) from a
  settled pose (median, 95th percentile, max);
- linearity: an affine model ``pose = A u + c`` fitted by least squares to the settled poses
  (position, and rotation vector relative to home, of every control point) and its error on fresh
  commands, as ``dq_dist`` (kmfjax's distance; sigma 0.03 is about 3.4 degrees) and in mm and degrees:
  how far the robot is from a linear map (a rigid chain's forward kinematics measured the same way,
  ``--robot continuum9``, is given beside it);
- buckling: commands whose settle blew up (non-finite) or never settled in ``--max-steps``.

Usage::

    python experiments/tdcr_properties.py --robot tdcr2 [--samples 400]
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from kmfjax.sim import robots
from kmfjax.sim.targets import TASK_JOINTS  # noqa: F401  (keeps the import order of the package)


def _poses(robot, data):
    ids = robot.site_ids
    return data.site_xpos[ids].copy(), data.site_xmat[ids].reshape(-1, 3, 3).copy()


def _settle(robot, u, data=None, tol=1e-3, max_steps=2000):
    """C MuJoCo settle: ``(data, steps)``; ``steps = -1`` if it did not settle (or blew up)."""
    model = robot.model
    if data is None:
        data = mujoco.MjData(model)
    data.ctrl[:] = u
    for i in range(1, max_steps + 1):
        mujoco.mj_step(model, data)
        if not np.all(np.isfinite(data.qvel)):
            return data, -1
        if np.abs(data.qvel).max() < tol:
            mujoco.mj_kinematics(model, data)
            return data, i
    mujoco.mj_kinematics(model, data)
    return data, -1


def _rotvec(R, R0):
    return Rotation.from_matrix(np.einsum("nab,ncb->nac", R, R0)).as_rotvec()  # R R0^T, world frame


def _dq(p, R):
    """Unit DQs (w, x, y, z real; dual) of poses, for kmfjax's dq_dist."""
    from kmfjax.dq import dq_from_mujoco
    return np.asarray(dq_from_mujoco(p.astype(np.float32), R.reshape(-1, 9).astype(np.float32)))


def measure(name: str, samples: int, q_range: float, tol: float, step: float, max_steps: int, seed: int = 0):
    robot = robots.make(name)
    rng = np.random.default_rng(seed)
    home = np.asarray(robot.home, float)
    jr = robot.joint_range
    lo, hi = np.maximum(home - q_range, jr[:, 0]), np.minimum(home + q_range, jr[:, 1])
    tendon = robot.drives == "tendons"
    dt = robot.model.opt.timestep

    def settle(u, data=None):
        if tendon:
            return _settle(robot, u, data, tol, max_steps)
        d = mujoco.MjData(robot.model) if data is None else data
        d.qpos[robot.qpos_adr] = u
        mujoco.mj_kinematics(robot.model, d)
        return d, 0

    d0, home_steps = settle(home)
    p0, R0 = _poses(robot, d0)
    U = rng.uniform(lo, hi, (2 * samples, len(home)))
    P, W, steps, small, bad = [], [], [], [], 0
    t0 = time.perf_counter()
    for k, u in enumerate(U):
        d, s = settle(u)
        if s < 0:
            bad += 1
        p, R = _poses(robot, d)
        P.append(p)
        W.append(_rotvec(R, R0))
        steps.append(s)
        if tendon and k < samples:  # a controller-sized step from this settled pose
            u2 = np.clip(u + step * rng.choice([-1.0, 1.0], len(u)), jr[:, 0], jr[:, 1])
            _, s2 = settle(u2, d)
            small.append(s2)
    wall = time.perf_counter() - t0
    P, W, steps = np.array(P), np.array(W), np.array(steps)
    ok = np.all(np.isfinite(P.reshape(len(P), -1)), axis=1) & np.all(np.isfinite(W.reshape(len(W), -1)), axis=1)
    tip = P[:, -1] - p0[-1]
    ang = np.degrees(np.linalg.norm(W[:, -1], axis=1))
    # Affine fit on the first half, tested on the second.
    X = np.hstack([U, np.ones((len(U), 1))])
    Y = np.hstack([P.reshape(len(P), -1), W.reshape(len(W), -1)])
    fit, test = np.arange(samples), np.arange(samples, 2 * samples)
    fit, test = fit[ok[fit]], test[ok[test]]
    A, *_ = np.linalg.lstsq(X[fit], Y[fit], rcond=None)
    Yh = X[test] @ A
    n = P.shape[1]
    ph = Yh[:, :3 * n].reshape(-1, n, 3)
    wh = Yh[:, 3 * n:].reshape(-1, n, 3)
    pos_err = np.linalg.norm(ph - P[test], axis=-1) * 1e3  # mm, (T, n)
    Rh = Rotation.from_rotvec(wh.reshape(-1, 3)).as_matrix().reshape(-1, n, 3, 3) @ R0[None]
    Rt = Rotation.from_rotvec(W[test].reshape(-1, 3)).as_matrix().reshape(-1, n, 3, 3) @ R0[None]
    rot_err = np.degrees(np.linalg.norm(Rotation.from_matrix(
        np.einsum("tnab,tncb->tnac", Rh, Rt).reshape(-1, 3, 3)).as_rotvec(), axis=-1)).reshape(-1, n)
    from kmfjax.dq import dq_dist
    dist = np.asarray(dq_dist(np.stack([_dq(p, R) for p, R in zip(ph, Rh)]),
                              np.stack([_dq(p, R) for p, R in zip(P[test], Rt)])))  # (T, n)
    spread = np.asarray(dq_dist(np.stack([_dq(p, R) for p, R in zip(P[test], Rt)]),
                                np.broadcast_to(_dq(p0, R0), (len(test), n, 8))))
    q = lambda x, p: float(np.percentile(x, p))  # noqa: E731
    s_ok = steps[steps > 0]
    out = {
        "robot": name, "actuators": len(home), "points": n, "samples": int(2 * samples), "wall_s": wall,
        "tip_dist_mm_median": q(np.linalg.norm(tip[ok], axis=1) * 1e3, 50),
        "tip_dist_mm_max": float(np.max(np.linalg.norm(tip[ok], axis=1)) * 1e3),
        "tip_angle_deg_median": q(ang[ok], 50), "tip_angle_deg_max": float(np.max(ang[ok])),
        "tip_box_mm": (np.ptp(P[ok, -1], axis=0) * 1e3).round(1).tolist(),
        "target_dq_dist_median": q(spread.max(axis=1), 50),
        "linear_dq_dist_median": q(dist.max(axis=1), 50), "linear_dq_dist_p90": q(dist.max(axis=1), 90),
        "linear_pos_mm_median": q(pos_err.max(axis=1), 50), "linear_rot_deg_median": q(rot_err.max(axis=1), 50),
        "unsettled_or_blown": int(bad),
    }
    if tendon:
        sm = np.array(small)
        out.update({"home_settle_steps": int(home_steps), "dt_s": dt,
                    "settle_steps_median": q(s_ok, 50), "settle_steps_p95": q(s_ok, 95), "settle_steps_max": int(s_ok.max()),
                    "step_settle_steps_median": q(sm[sm > 0], 50), "step_settle_steps_p95": q(sm[sm > 0], 95),
                    "step_settle_steps_max": int(sm.max()), "step_unsettled": int(np.sum(sm < 0))})
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", nargs="+", default=["tdcr2", "tdcr3", "continuum9"])
    ap.add_argument("--samples", type=int, default=200, help="fitting commands (as many again to test the fit)")
    ap.add_argument("--q-range", type=float, default=None, help="default: conf/task/random_tdcr.yaml's for a TDCR, "
                                                                 "conf/task/random.yaml's otherwise")
    ap.add_argument("--tol", type=float, default=1e-3)
    ap.add_argument("--step", type=float, default=0.05)
    ap.add_argument("--max-steps", type=int, default=2000)
    a = ap.parse_args(argv)
    from omegaconf import OmegaConf

    from kmfjax._config_paths import conf_dir
    for name in a.robot:
        r = robots.make(name)
        task = "random_tdcr" if r.drives == "tendons" else "random"
        qr = a.q_range if a.q_range is not None else float(OmegaConf.load(conf_dir() / "task" / f"{task}.yaml").q_range)
        res = measure(name, a.samples, qr, a.tol, a.step, a.max_steps)
        res["q_range"] = qr
        print(f"## {name}")
        for k, v in res.items():
            print(f"  {k}: {round(v, 4) if isinstance(v, float) else v}")


if __name__ == "__main__":
    main()
