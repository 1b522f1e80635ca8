"""Benchmark of the DQ regression: PGD settings vs float64 SciPy SLSQP.

Prints one table: for each solver setting, the optimality gap against SLSQP
(float64, ``scipy.optimize.minimize(method="SLSQP")`` from ``w = 0`` and from
a second start, best kept) on ``--oracle`` problems, and the time of one
batched, jit-compiled solve (after compilation, median of ``--repeats``) at
each batch size. The SLSQP row is a Python loop over problems; its time at a
batch size is the measured per-problem time times the batch size.

    python experiments/bench_regression.py            # full table (CPU: a few minutes)
    python experiments/bench_regression.py --quick    # small smoke run
"""

from __future__ import annotations

import argparse
import itertools
import time

import jax
import numpy as np
from scipy.optimize import minimize

import kmfjax.dq as kd
from kmfjax.control.regression import RegressionConfig, dqreg


def make_problems(seed: int, n: int, k: int = 4, angle: float = 0.1, trans: float = 0.01, weight: float = 1.5):
    """Random regression problems like the controller's (float64 NumPy).

    Observations: displacements with rotation angle uniform in ``[0, angle]``
    about random axes and Gaussian translations of scale ``trans``. Desired
    displacement: a combination with weights uniform in ``[-weight, weight]``; for odd
    problems perturbed out of the observations' span.
    """
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=(n, k, 3))
    axis /= np.linalg.norm(axis, axis=-1, keepdims=True)
    theta = rng.uniform(0, angle, (n, k, 1))
    r = np.concatenate([np.cos(theta / 2), np.sin(theta / 2) * axis], -1)
    t = trans * rng.normal(size=(n, k, 3))
    w_true = rng.uniform(-weight, weight, (n, k))
    with jax.enable_x64(True):
        Q = kd.dq_from_pose(t, r)
        d = kd.dqlc(Q, w_true)
        ax = rng.normal(size=(n, 3))
        ax /= np.linalg.norm(ax, axis=-1, keepdims=True)
        th = rng.uniform(0, 0.02, (n, 1))
        noise = kd.dq_from_pose(0.002 * rng.normal(size=(n, 3)), np.concatenate([np.cos(th / 2), np.sin(th / 2) * ax], -1))
        odd = (np.arange(n) % 2 == 1)[:, None]
        d = np.where(odd, np.asarray(kd.dq_mul(d, noise)), np.asarray(d))
        return d, np.asarray(Q), w_true


def _value64(d, Q, w):
    with jax.enable_x64(True):
        return np.asarray(kd.dq_dist(d, kd.dqlc(Q, w)))


_objective64 = jax.jit(lambda w, d, Q: kd.dq_dist_sq(d, kd.dqlc(Q, w)))


def slsqp(d, Q, w_guess, box):
    """Float64 SLSQP, best of starts 0 and ``w_guess``. Returns ``(w, dist)``.

    The objective (squared distance, same minimiser) is one compiled float64
    call, so the loop pays Python and SciPy overhead, not compilation.
    """
    best = None
    for x0 in (np.zeros(Q.shape[0]), w_guess):
        res = minimize(lambda w: float(_objective64(w, d, Q)), x0, method="SLSQP", bounds=[box] * Q.shape[0],
                       options={"ftol": 1e-14, "maxiter": 500})
        w = np.clip(res.x, *box)
        v = float(np.sqrt(_objective64(w, d, Q)))
        if best is None or v < best[1]:
            best = (w, v)
    return best


def time_call(fn, *args, repeats: int) -> float:
    jax.block_until_ready(fn(*args))  # compile
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batches", type=int, nargs="+", default=[1, 64, 1024, 16384])
    ap.add_argument("--iterations", type=int, nargs="+", default=[25, 50, 100, 200])
    ap.add_argument("--warm-starts", nargs="+", default=["zero", "linear", "gauss_newton"])
    ap.add_argument("--oracle", type=int, default=200, help="problems solved by SLSQP for the gap")
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--k", type=int, default=4)
    ap.add_argument("--angle", type=float, nargs="+", default=[0.1, 0.4],
                    help="largest rotation of the observations (rad); one table block per value")
    ap.add_argument("--trans", type=float, default=0.01, help="translation scale of the observations (m)")
    ap.add_argument("--quick", action="store_true", help="tiny sizes, for a smoke test")
    args = ap.parse_args(argv)
    if args.quick:
        args.batches, args.iterations, args.oracle, args.repeats = [8], [25], 8, 2
        args.warm_starts, args.angle = ["gauss_newton"], args.angle[:1]
    if min(args.batches) < 1 or args.oracle < 1 or min(args.iterations) < 1:
        ap.error("batch sizes, iterations and --oracle must be >= 1")
    if min(args.angle) <= 0 or not args.trans > 0:
        ap.error("--angle values and --trans must be > 0")

    n = max(max(args.batches), args.oracle)
    box = (RegressionConfig().w_min, RegressionConfig().w_max)
    m = args.oracle
    print(f"device: {jax.devices()[0].device_kind} ({jax.default_backend()}), k = {args.k}, float32 PGD vs float64 SLSQP")
    for angle in args.angle:
        block(args, n, m, box, angle)


def block(args, n: int, m: int, box, angle: float) -> None:
    """One table block: the problems with rotations up to ``angle`` (rad)."""
    d64, Q64, w_true = make_problems(0, n, k=args.k, angle=angle, trans=args.trans)
    d32, Q32 = d64.astype(np.float32), Q64.astype(np.float32)
    t0 = time.perf_counter()
    with jax.enable_x64(True):
        ref = [slsqp(d64[i], Q64[i], 0.5 * w_true[i], box) for i in range(m)]
    slsqp_per_problem = (time.perf_counter() - t0) / m
    ref_v = np.array([r[1] for r in ref])

    print(f"\nrotations up to {angle:g} rad, translations of scale {args.trans:g} m: gap = PGD distance - SLSQP "
          f"distance on {m} problems (distances of order {np.median(ref_v):.3g})")
    head = f"{'solver':<28}{'max gap':>10}{'p99 gap':>10}{'<=1e-3':>8}" + "".join(f"{'b=' + str(b):>12}" for b in args.batches)
    print(head)
    print("-" * len(head))
    row = f"{'SLSQP f64 (Python loop)':<28}{0:>10.1e}{0:>10.1e}{1:>8.3f}"
    row += "".join(f"{slsqp_per_problem * b * 1e3:>10.1f}ms" for b in args.batches)
    print(row)
    for ws, it in itertools.product(args.warm_starts, args.iterations):
        cfg = RegressionConfig(iterations=it, warm_start=ws)
        solve = jax.jit(jax.vmap(lambda a, b, c=cfg: dqreg(a, b, c)))
        w, _ = solve(d32[:m], Q32[:m])
        gap = _value64(d64[:m], Q64[:m], np.asarray(w, dtype=np.float64)) - ref_v
        row = f"{'PGD ' + ws + ' x' + str(it):<28}{gap.max():>10.1e}{np.quantile(gap, 0.99):>10.1e}{np.mean(gap <= 1e-3):>8.3f}"
        for b in args.batches:
            row += f"{time_call(solve, d32[:b], Q32[:b], repeats=args.repeats) * 1e3:>10.2f}ms"
        print(row, flush=True)

if __name__ == "__main__":
    main()
