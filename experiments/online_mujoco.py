"""The online controller driving a C MuJoCo arm (not MJX) through a simulated tracker, step by step.

    python experiments/online_mujoco.py                       # continuum9, 3 points, probing for S
    python experiments/online_mujoco.py --realtime --noise 0.001,0.005 --dropout 0.05
    python experiments/online_mujoco.py --oracle-S --seed 3
    python experiments/online_mujoco.py --path circle --steps 250    # follow a moving target at the tip

This is the loop a real robot runs, with ``mujoco.MjData`` and ``mj_step`` standing in for the arm
and a few lines of NumPy for the tracker:

1. read the control points' poses (``site_xpos``, ``site_xmat``) as 4x4 matrices, add Gaussian
   noise (position m, rotation rad) and drop a point's frame with probability ``--dropout`` (a
   row of NaN);
2. ``b = ctrl.step(poses, targets, format="matrix")`` (``kmfjax.online.OnlineController``);
3. add ``b`` to the position servos' set points (clipped to their ranges) and step the physics
   for one controller period (``--period`` s; with ``--realtime`` the loop also waits for the
   wall clock).

Each line printed is one controller step: the phase and the true distance (``dq_dist``, no
tracker noise) of every point to its target. The target is a random reachable pose (joints
uniform in +-0.6 rad, ``--seed``), the robustness experiment's task.

``--path circle`` (or ``ellipse``, ``figure_eight``, ``line``, ``waypoints``) follows a moving target at the
tip instead (``task=circle``'s path: radius 50 mm at 2 mm a frame, orientation held, about a random pose the
model's inverse kinematics follows; ``kmfjax.sim.path_tasks``): the controller runs in tracking mode
(``OnlineController(tracking=True)``: no stop on success), is given the path's pose of the next frame at
every step, and the run ends with the tip's RMSE after lock-on (``kmfjax.analysis.tracking``).
"""

from __future__ import annotations

import argparse
import time

import kmfjax  # noqa: F401  (sets the CPU XLA flags before JAX starts)
import mujoco
import numpy as np

from kmfjax import online
from kmfjax.sim import robots
from kmfjax.control.episode import EpisodeSettings
from kmfjax.control.kmf import KMFConfig
from kmfjax.reference.dq import dq_dist, dq_from_mujoco

SITES = ["link3_end", "link6_end", "link9_end"]


def site_matrices(model, data, site_ids) -> np.ndarray:
    """``(n, 4, 4)`` world transforms of the sites."""
    T = np.tile(np.eye(4), (len(site_ids), 1, 1))
    T[:, :3, :3] = data.site_xmat[site_ids].reshape(-1, 3, 3)
    T[:, :3, 3] = data.site_xpos[site_ids]
    return T


def tracker(T: np.ndarray, rng: np.random.Generator, noise=(0.0, 0.0), dropout: float = 0.0) -> np.ndarray:
    """What a tracker reports of the true transforms ``T (n, 4, 4)``: noisy, with lost frames as NaN."""
    out = T.copy()
    n = len(T)
    out[:, :3, 3] += noise[0] * rng.normal(size=(n, 3))
    if noise[1] > 0:
        for i in range(n):
            v = noise[1] * rng.normal(size=3)
            a = np.linalg.norm(v)
            K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]]) / max(a, 1e-12)
            R = np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K  # Rodrigues
            out[i, :3, :3] = R @ out[i, :3, :3]
    out[rng.uniform(size=n) < dropout] = np.nan
    return out


def run(seed: int = 0, steps: int = 200, period: float = 0.008, noise=(0.0, 0.0), dropout: float = 0.0,
        probe: bool = True, realtime: bool = False, quiet: bool = False) -> dict:
    robot = robots.make("continuum9", sites=SITES)
    model = robot.model
    data = mujoco.MjData(model)
    sid = np.asarray(robot.site_ids)
    rng = np.random.default_rng(seed)
    # The target: the sites' poses at random joints (computed on a scratch MjData).
    goal = mujoco.MjData(model)
    goal.qpos[np.asarray(robot.qpos_adr)] = rng.uniform(-0.6, 0.6, robot.n_joints)
    mujoco.mj_kinematics(model, goal)
    targets = site_matrices(model, goal, sid)
    target_dq = dq_from_mujoco(goal.site_xpos[sid], goal.site_xmat[sid])
    mujoco.mj_forward(model, data)
    cfg = KMFConfig(discovery="probe") if probe else KMFConfig()
    ctrl = online.OnlineController(cfg, len(SITES), robot.n_joints, S=None if probe else robot.assignment(), key=seed,
                             tracker_noise=noise, settles=True)
    lo, hi = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
    substeps = max(1, round(period / model.opt.timestep))
    dist = []
    t_next = time.perf_counter()
    for i in range(steps):
        poses = tracker(site_matrices(model, data, sid), rng, noise, dropout)
        b = ctrl.step(poses, targets, format="matrix")
        data.ctrl[:] = np.clip(data.ctrl + b, lo, hi)
        for _ in range(substeps):
            mujoco.mj_step(model, data)
        mujoco.mj_kinematics(model, data)
        d = dq_dist(dq_from_mujoco(data.site_xpos[sid], data.site_xmat[sid]), target_dq)
        dist.append(d)
        if not quiet:
            print(f"step {i + 1:4d}  {ctrl.phase:<12}  dist " + "  ".join(f"{x:.4f}" for x in d), flush=True)
        if realtime:
            t_next += period
            time.sleep(max(0.0, t_next - time.perf_counter()))
        if ctrl.done:
            break
    final = dist[-1]
    if not quiet:
        print(f"{'reached' if ctrl.success else 'stopped: ' + ctrl.reason} after {ctrl.steps} steps; "
              f"true distances {np.round(final, 4).tolist()} (sigma {ctrl.episode.sigma})")
    return {"success": ctrl.success, "reason": ctrl.reason, "steps": ctrl.steps, "dist": np.asarray(dist),
            "truly": bool(np.all(final < ctrl.episode.sigma))}


def run_path(shape: str = "circle", seed: int = 0, steps: int = 250, period: float = 0.008, noise=(0.0, 0.0),
             dropout: float = 0.0, realtime: bool = False, quiet: bool = False) -> dict:
    """Follow a moving target at the tip of a C MuJoCo continuum9 (``steps`` frames); returns the tip's
    errors per frame (``pos`` m, ``rot`` rad) and the tracking metrics."""
    import jax

    from kmfjax.analysis.tracking import tracking_metrics
    from kmfjax.dq import dq_to_matrix
    from kmfjax.sim.path_tasks import trajectory_tasks
    from kmfjax.sim.plant import make_plant

    robot = robots.make("continuum9", sites=["link9_end"])
    model = robot.model
    data = mujoco.MjData(model)
    sid = np.asarray(robot.site_ids)
    rng = np.random.default_rng(seed)
    size = {"ellipse": [0.06, 0.03], "figure_eight": [0.05, 0.06]}.get(shape, [0.05, 0.05])
    tasks, reach = trajectory_tasks(make_plant(robot), jax.random.key(seed), 1, shape=shape, frames=steps + 1,
                                    speed=[0.002, np.radians(1.0)], size=size, turn=np.radians(30) if shape == "line" else 0.0,
                                    q_low=-1.5, q_high=1.5, waypoints=12, waypoint_range=0.1)
    path = np.asarray(tasks.path[0], np.float64)  # (T, 1, 8)
    frames = np.asarray(dq_to_matrix(tasks.path[0]), np.float64)  # (T, 1, 4, 4)
    mujoco.mj_forward(model, data)
    ctrl = online.OnlineController(KMFConfig(), 1, robot.n_joints, S=robot.assignment(), key=seed,
                                   tracker_noise=noise, settles=True, tracking=True,
                                   episode=EpisodeSettings(budget=steps))
    lo, hi = model.actuator_ctrlrange[:, 0], model.actuator_ctrlrange[:, 1]
    substeps = max(1, round(period / model.opt.timestep))
    pos, rot, dist = [], [], []
    t_next = time.perf_counter()
    for i in range(steps + 1):
        true = site_matrices(model, data, sid)
        want = frames[i]
        pos.append(np.linalg.norm(true[:, :3, 3] - want[:, :3, 3], axis=-1))
        cos = np.clip((np.trace(np.swapaxes(want[:, :3, :3], 1, 2) @ true[:, :3, :3], axis1=1, axis2=2) - 1) / 2, -1, 1)
        rot.append(np.arccos(cos))
        dist.append(dq_dist(dq_from_mujoco(true[:, :3, 3], true[:, :3, :3]), path[i]))
        if not quiet:
            print(f"frame {i:4d}  {ctrl.phase:<12}  tip error {1e3 * pos[-1][0]:7.2f} mm {np.degrees(rot[-1][0]):6.2f} deg",
                  flush=True)
        if i == steps or ctrl.done:
            break
        poses = tracker(true, rng, noise, dropout)
        b = ctrl.step(poses, frames[min(i + 1, steps)], format="matrix")  # aim where the next frame should be
        data.ctrl[:] = np.clip(data.ctrl + b, lo, hi)
        for _ in range(substeps):
            mujoco.mj_step(model, data)
        mujoco.mj_kinematics(model, data)
        if realtime:
            t_next += period
            time.sleep(max(0.0, t_next - time.perf_counter()))
    pos, rot, dist = np.asarray(pos)[None], np.asarray(rot)[None], np.asarray(dist)[None]
    met = tracking_metrics(pos, rot, dist, ctrl.episode.sigma)
    out = {"pos": pos[0], "rot": rot[0], "lock_on": int(met["lock_on"][0]), "rmse_pos_mm": float(met["rmse_pos_mm"][0, 0]),
           "rmse_rot_deg": float(met["rmse_rot_deg"][0, 0]), "path_reach_mm": float(1e3 * np.asarray(reach)[0, 0])}
    if not quiet:
        print(f"{shape}: locked on at frame {out['lock_on']}; after it the tip's RMSE {out['rmse_pos_mm']:.2f} mm, "
              f"{out['rmse_rot_deg']:.2f} deg (the model's inverse kinematics misses the path by {out['path_reach_mm']:.2f} mm)")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=0, help="the target and the tracker's noise")
    ap.add_argument("--steps", type=int, default=200, help="at most this many controller steps")
    ap.add_argument("--period", type=float, default=0.008, help="controller period in s (physics steps of 2 ms)")
    ap.add_argument("--noise", default="0,0", help="tracker noise: position std (m), rotation std (rad)")
    ap.add_argument("--dropout", type=float, default=0.0, help="probability that a point's frame is lost")
    ap.add_argument("--oracle-S", action="store_true", help="give S from the model instead of probing for it")
    ap.add_argument("--realtime", action="store_true", help="wait for the wall clock each period")
    ap.add_argument("--path", choices=["circle", "ellipse", "figure_eight", "line", "waypoints"],
                    help="follow a moving target at the tip (tracking mode) instead of reaching")
    args = ap.parse_args(argv)
    noise = tuple(float(x) for x in args.noise.split(","))
    if len(noise) != 2 or min(noise) < 0 or not 0 <= args.dropout < 1 or args.steps < 1 or args.period <= 0:
        ap.error("--noise takes two stds >= 0, --dropout a probability < 1, --steps >= 1, --period > 0")
    if args.path:
        return run_path(args.path, args.seed, args.steps, args.period, noise, args.dropout, args.realtime)
    return run(args.seed, args.steps, args.period, noise, args.dropout, not args.oracle_S, args.realtime)


if __name__ == "__main__":
    main()
