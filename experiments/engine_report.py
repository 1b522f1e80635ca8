"""The paper's Table 2 and robustness measurements with the engine (issue 5's targets).

    python experiments/engine_report.py table2 --seeds 32
    python experiments/engine_report.py robustness --episodes 1000 --points 3

Table 2: one control point at the end effector of continuum9, the last n
joints enabled (n = 2..9), from q = 0 to the paper's target; steps to reach
(median and quartiles over seeds), success within the budget. All eight DOF
settings share one compilation (the enabled mask is data).

Robustness: 1, 2 or 3 control points (Table 3 arrangements), random reachable
targets (joints uniform in +-q_range), success within the budget with a
Wilson 95% interval.
"""

from __future__ import annotations

import argparse
import time

import kmfjax  # noqa: F401
import jax
import numpy as np

from kmfjax import robots
from kmfjax.controller import KMFConfig
from kmfjax.engine import EngineConfig, oracle_assignment, run_episodes
from kmfjax.plant import PlantConfig, make_plant
from kmfjax.stats import wilson_interval
from kmfjax.targets import named_task, random_tasks, stack_tasks

PAPER_TABLE2 = {2: 21, 3: 40, 4: 42, 5: 35, 6: 41, 7: 76, 8: 127, 9: 150}
ARRANGEMENTS = {1: ["link9_end"], 2: ["link5_end", "link9_end"], 3: ["link3_end", "link6_end", "link9_end"]}


def table2(seeds: int, cfg: KMFConfig):
    robot = robots.make("continuum9", sites=ARRANGEMENTS[1])
    print(f"Table 2 (continuum9, end effector, sigma {cfg.sigma}, budget {cfg.budget}, {seeds} seeds)")
    print(f"{'DOF':>4}{'paper':>7}{'median':>8}{'q25':>6}{'q75':>6}{'success':>9}")
    for n in range(2, 10):
        plant = make_plant(robot, PlantConfig(n_enabled=n))
        tasks = stack_tasks(named_task(plant, "table2"), seeds)
        res = run_episodes(plant, tasks, cfg, jax.random.key(n), S=oracle_assignment(robot, plant),
                           engine=EngineConfig(chunk_size=seeds))
        st = np.where(res["success"], res["steps"], cfg.budget)
        q25, med, q75 = np.quantile(st, [0.25, 0.5, 0.75])
        print(f"{n:>4}{PAPER_TABLE2[n]:>7}{med:>8.1f}{q25:>6.0f}{q75:>6.0f}{res['success'].mean():>9.3f}", flush=True)


def robustness(episodes: int, points: int, q_range: float, cfg: KMFConfig, chunk: int):
    robot = robots.make("continuum9", sites=ARRANGEMENTS[points])
    plant = make_plant(robot)
    tasks = random_tasks(plant, jax.random.key(2021), episodes, -q_range, q_range)
    t0 = time.perf_counter()
    res = run_episodes(plant, tasks, cfg, jax.random.key(0), S=oracle_assignment(robot, plant),
                       engine=EngineConfig(chunk_size=min(chunk, episodes)))
    wall = time.perf_counter() - t0
    s = int(res["success"].sum())
    lo, hi = wilson_interval(s, episodes)
    st = res["steps"][res["success"]]
    print(f"robustness: {points} point(s) {ARRANGEMENTS[points]}, {episodes} random targets (+-{q_range} rad): "
          f"success {s}/{episodes} = {s / episodes:.3f} [95% CI {lo:.3f}, {hi:.3f}] (paper: 82/100 with 3 points); "
          f"steps median {np.median(st):.0f}, q25 {np.quantile(st, 0.25):.0f}, q75 {np.quantile(st, 0.75):.0f}; "
          f"{wall:.0f} s incl. compilation on {jax.default_backend()}", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=["table2", "robustness"])
    ap.add_argument("--seeds", type=int, default=32)
    ap.add_argument("--episodes", type=int, default=1000)
    ap.add_argument("--points", type=int, nargs="+", default=[3])
    ap.add_argument("--q-range", type=float, default=0.6)
    ap.add_argument("--chunk", type=int, default=256)
    args = ap.parse_args(argv)
    cfg = KMFConfig()
    if args.what == "table2":
        table2(args.seeds, cfg)
    else:
        for p in args.points:
            robustness(args.episodes, p, args.q_range, cfg, args.chunk)


if __name__ == "__main__":
    main()
