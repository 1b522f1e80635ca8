"""Sweeps behind the controller defaults (continuum9, kinematic plant, random targets).

Runs a grid of ``KMFConfig`` overrides on the same random reachable targets
(3 control points at the ends of links 3, 6, 9, joints uniform in
``+-q_range``) and prints success within the budget (with a Wilson 95%
interval), median steps and mean exploration steps per setting.

    python experiments/sweep_defaults.py --episodes 128 --grid k=6,10,14 tau=0.05,0.1
"""

from __future__ import annotations

import argparse
import itertools
import time

import kmfjax  # noqa: F401
import jax
import numpy as np

from kmfjax.sim import robots
from kmfjax.control.episode import EpisodeSettings
from kmfjax.control.kmf import KMFConfig
from kmfjax.control.registry import SHARED
from kmfjax.engine.rollout import EngineConfig, oracle_assignment, run_episodes
from kmfjax.sim.plant import PlantConfig, make_plant
from kmfjax.analysis.stats import wilson_interval
from kmfjax.sim.targets import random_tasks


def _value(text: str):
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return text


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--episodes", type=int, default=128)
    ap.add_argument("--q-range", type=float, default=0.6)
    ap.add_argument("--sites", nargs="+", default=["link3_end", "link6_end", "link9_end"])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--grid", nargs="*", default=[], help="key=v1,v2 ... (KMFConfig fields)")
    ap.add_argument("--base", nargs="*", default=[], help="key=value fixed overrides")
    args = ap.parse_args(argv)
    robot = robots.make("continuum9", sites=args.sites)
    plant = make_plant(robot, PlantConfig())
    S = oracle_assignment(robot, plant)
    tasks = random_tasks(plant, jax.random.key(args.seed), args.episodes, -args.q_range, args.q_range)
    base = dict(kv.split("=", 1) for kv in args.base)
    base = {k: _value(v) for k, v in base.items()}
    keys, values = [], []
    for g in args.grid:
        k, vs = g.split("=", 1)
        keys.append(k)
        values.append([_value(v) for v in vs.split(",")])
    print(f"continuum9, points {args.sites}, {args.episodes} random targets (joints uniform in +-{args.q_range}), base {base}")
    print(f"{'setting':<40}{'success':>9}{'95% CI':>16}{'median steps':>14}{'explore':>9}{'s':>7}")
    for combo in itertools.product(*values) if keys else [()]:
        over = dict(zip(keys, combo))
        settings = {**base, **over}  # the episode's (sigma, budget, confirm) and the controller's
        episode = EpisodeSettings(**{k: v for k, v in settings.items() if k in SHARED})
        cfg = KMFConfig(**{k: v for k, v in settings.items() if k not in SHARED})
        t0 = time.perf_counter()
        res = run_episodes(plant, tasks, cfg, jax.random.key(0), S=S, engine=EngineConfig(chunk_size=min(256, args.episodes)),
                           episode=episode)
        wall = time.perf_counter() - t0
        s = int(res["success"].sum())
        lo, hi = wilson_interval(s, args.episodes)
        med = np.median(res["steps"][res["success"]]) if s else float("nan")
        label = " ".join(f"{k}={v}" for k, v in over.items()) or "defaults"
        print(f"{label:<40}{s / args.episodes:>9.3f}{f'[{lo:.3f}, {hi:.3f}]':>16}{med:>14.1f}"
              f"{res['explore_steps'].mean():>9.1f}{wall:>7.1f}", flush=True)


if __name__ == "__main__":
    main()
