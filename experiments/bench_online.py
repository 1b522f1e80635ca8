"""Per-step latency of ``kmfjax.online.OnlineController``: what a real-time loop waits for each frame.

    python experiments/bench_online.py                   # 1, 3 and 5 points at k = 12, 1,000 steps each
    python experiments/bench_online.py --points 3 --steps 200
    python experiments/bench.py --online                 # the same table

continuum9 (9 joints) under the default KMF controller with ``k=12``; the poses of each frame are
the arm's own (MJX kinematics at the commanded joints, computed outside the timed call) and the targets are 10 m away, so the controller never stops and every step does the full
work (exploration, then the regression). Timed: one ``ctrl.step(poses, targets)`` from NumPy in to
NumPy out (pose checks, the compiled step, the copy back). The first call compiles and is reported
apart; p50, p99 and max are over the ``--steps`` calls after it. Goal (issue 22): p99 <= 10 ms on
the 2-core CPU for 3 points, a 100 Hz loop.
"""

from __future__ import annotations

import argparse
import time

import kmfjax  # noqa: F401  (sets the CPU XLA flags before JAX starts)

import jax
import jax.numpy as jnp
import numpy as np
import pandas as pd

from kmfjax import online
from kmfjax.sim import robots
from kmfjax.control.episode import EpisodeSettings
from kmfjax.control.kmf import KMFConfig
from kmfjax.engine.rollout import oracle_assignment
from kmfjax.sim.plant import make_plant, poses_at
from kmfjax.reference.dq import qmul

SITES = {1: ["link9_end"], 3: ["link3_end", "link6_end", "link9_end"],
         5: ["link1_end", "link3_end", "link5_end", "link7_end", "link9_end"]}


def latency(n_points: int, steps: int = 1000, k: int = 12) -> dict:
    """One row: compile (the first call) and p50/p99/max of the next ``steps`` calls, in ms."""
    if n_points not in SITES:
        raise ValueError(f"--points: one of {sorted(SITES)}, got {n_points}")
    robot = robots.make("continuum9", sites=SITES[n_points])
    plant = make_plant(robot)
    S = oracle_assignment(robot, plant)
    cfg = KMFConfig(k=k)
    ctrl = online.OnlineController(cfg, plant.n_points, plant.n_joints, S=np.asarray(S), key=0,
                                   episode=EpisodeSettings(budget=10 * steps))
    pose = jax.jit(poses_at)
    far = np.array(pose(plant, jnp.full(9, 0.3)))
    # The same orientations at (10, 0, 0) m: unreachable.
    far[:, 4:] = 0.5 * qmul(np.array([0.0, 10.0, 0.0, 0.0]), far[:, :4])
    q = np.zeros(9)
    times = []
    for i in range(steps + 1):
        obs = np.asarray(pose(plant, jnp.asarray(q, jnp.float32)))
        t0 = time.perf_counter()
        b = ctrl.step(obs, far)
        times.append(time.perf_counter() - t0)
        q = q + b
    if ctrl.done:
        raise RuntimeError(f"the controller stopped ({ctrl.reason}) before {steps} steps: not a full-work latency")
    t = np.asarray(times[1:]) * 1e3
    return {"points": n_points, "k": k, "steps": steps, "compile_s": times[0], "p50_ms": np.percentile(t, 50),
            "p99_ms": np.percentile(t, 99), "max_ms": t.max(), "phase_at_end": ctrl.phase}


def table(points=(1, 3, 5), steps: int = 1000, k: int = 12) -> pd.DataFrame:
    rows = []
    for n in points:
        rows.append(latency(n, steps, k))
        r = rows[-1]
        print(f"  {n} point(s): compile {r['compile_s']:.1f} s, p50 {r['p50_ms']:.2f} ms, p99 {r['p99_ms']:.2f} ms, "
              f"max {r['max_ms']:.2f} ms", flush=True)
    return pd.DataFrame(rows)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", default="1,3,5", help="comma-separated numbers of control points (1, 3, 5)")
    ap.add_argument("--steps", type=int, default=1000, help="timed steps after the first (compiling) call")
    ap.add_argument("--k", type=int, default=12, help="KMF's neighbours per regression")
    ap.add_argument("--out", help="write the table as CSV to this path")
    args = ap.parse_args(argv)
    if args.steps < 1:
        ap.error("--steps must be >= 1")
    d = jax.devices()[0]
    print(f"device: {d.platform} ({d.device_kind}); jax {jax.__version__}\nOnline controller latency, continuum9, k={args.k}, "
          f"{args.steps} steps after the first", flush=True)
    out = table(tuple(int(p) for p in args.points.split(",")), args.steps, args.k)
    print(out.to_string(index=False, float_format="{:.2f}".format))
    if args.out:
        out.to_csv(args.out, index=False)
    return out


if __name__ == "__main__":
    main()
