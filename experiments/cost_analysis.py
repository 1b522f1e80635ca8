"""The episode program's size and cost: where its operations come from, what XLA makes of them, how long
it takes to compile, to load back compiled and to run, and (on a GPU) what bounds it.

    python experiments/cost_analysis.py                          # CPU: batch 64
    python experiments/cost_analysis.py --batch 16384 --profile DIR   # GPU: also a jax.profiler trace, read back
    python experiments/cost_analysis.py --overrides controller=broyden plant=dynamic

The workload is the robustness experiment's (``experiments/bench.py``: continuum9, 3 control points, budget
150, KMF defaults), one chunk of ``--batch`` episodes. Tables:

1. **Operations by origin** (``kmfjax.engine.op_count``): the episode program's jaxpr, every equation counted
   once (``static``: the size of what is compiled) and as often as it runs in one episode (``per episode``:
   equations inside a scan of length T count T times; a ``while`` counts once, as its trip count is not
   static), grouped by the chain of kmfjax functions that made it (innermost ``--depth``), MJX's own code
   under the kmfjax function that called it.
2. **The compiled program**: StableHLO operations, optimised HLO instructions and fusions (kernels), XLA's
   cost analysis (flops, bytes accessed; of the loop bodies once, not times their trip counts), the compile
   time, the size of the serialised executable (what the compilation cache keeps) and the time to load it back (what a warm start pays), and
   the run time (median of ``--repeats`` calls after the first) in episodes/s.
3. With ``--profile``: the GPU kernels of one run, read from the trace (count, summed and merged busy time,
   the span), so busy / span says whether the device computes or waits for launches.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import glob
import gzip
import json
import os
import re
import sys
import time

import kmfjax  # noqa: F401  (sets the CPU XLA flags before JAX starts)
import jax
import numpy as np
from jax.experimental import serialize_executable

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench import device_name, workload  # noqa: E402

from kmfjax.control import regression  # noqa: E402
from kmfjax.engine import op_count, program_store  # noqa: E402
from kmfjax.engine.rollout import n_iterations, run_episodes  # noqa: E402


class _Captured(Exception):
    pass


def episode_program(p, c, key, B: int):
    """``(jitted, args)`` of the first chunk's episode program, as ``run_episodes`` would call it."""
    seen = {}
    original = program_store.call

    def capture(name, static, jitted, args):
        if name == "episodes":
            seen["fn"], seen["args"] = jitted, args
            raise _Captured
        return original(name, static, jitted, args)

    program_store.call = capture
    try:
        tasks = jax.tree_util.tree_map(lambda x: np.asarray(x)[:B], c.tasks)
        run_episodes(c.plant, tasks, p.controller, key, S=c.S, engine=dataclasses.replace(p.engine, chunk_size=B),
                     episode=p.episode)
    except _Captured:
        pass
    finally:
        program_store.call = original
    return seen["fn"], seen["args"]


def op_table(fn, args, top: int, depth: int = 2, grep: str = "") -> str:
    static, dynamic = op_count.count(jax.make_jaxpr(fn)(*args), depth)
    S, D = sum(static.values()), sum(dynamic.values())
    lines = [f"{'origin (innermost kmfjax functions)':<78} {'static':>8} {'share':>6} {'per episode':>12} {'share':>6}"]
    rows = [(o, n) for o, n in static.most_common() if grep in o][:top]
    for o, n in rows:
        lines.append(f"{o[-78:]:<78} {n:>8} {n / S:>6.1%} {dynamic[o]:>12} {dynamic[o] / D:>6.1%}")
    mjx_s = sum(n for o, n in static.items() if o.startswith("mjx"))
    mjx_d = sum(n for o, n in dynamic.items() if o.startswith("mjx"))
    lines.append(f"{'all of MJX':<78} {mjx_s:>8} {mjx_s / S:>6.1%} {mjx_d:>12} {mjx_d / D:>6.1%}")
    lines.append(f"{'total':<78} {S:>8} {1:>6.1%} {D:>12} {1:>6.1%}")
    return "\n".join(lines)


def gpu_kernels(trace_dir: str) -> dict:
    """Kernel events of the newest perfetto trace under ``trace_dir``: count, summed and merged busy seconds,
    and the span from the first kernel's start to the last one's end."""
    files = sorted(glob.glob(os.path.join(trace_dir, "**", "*.trace.json.gz"), recursive=True), key=os.path.getmtime)
    if not files:
        return {}
    with gzip.open(files[-1], "rt") as f:
        events = json.load(f)
    events = events.get("traceEvents", events) if isinstance(events, dict) else events
    names = {e["pid"]: e.get("args", {}).get("name", "") for e in events
             if e.get("ph") == "M" and e.get("name") == "process_name"}
    gpu = {pid for pid, n in names.items() if re.search(r"GPU|gpu|/device:", n) and "CPU" not in n}
    spans = sorted((float(e["ts"]), float(e["ts"]) + float(e.get("dur", 0))) for e in events
                   if e.get("ph") == "X" and e.get("pid") in gpu)
    if not spans:
        return {"processes": sorted(set(names.values()))}
    busy, (s0, e0) = 0.0, spans[0]
    for s, e in spans[1:]:
        if s > e0:
            busy, s0, e0 = busy + (e0 - s0), s, e
        else:
            e0 = max(e0, e)
    busy += e0 - s0
    counts = collections.Counter(e.get("name", "") for e in events if e.get("ph") == "X" and e.get("pid") in gpu)
    return {"kernels": len(spans), "summed_s": sum(e - s for s, e in spans) * 1e-6, "busy_s": busy * 1e-6,
            "span_s": (spans[-1][1] - spans[0][0]) * 1e-6, "names": counts}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--overrides", nargs="*", default=[], help="config overrides of the workload")
    ap.add_argument("--repeats", type=int, default=3, help="timed runs after the first (their median is reported)")
    ap.add_argument("--top", type=int, default=25, help="rows of the operations table")
    ap.add_argument("--depth", type=int, default=2, help="kmfjax functions per origin in that table")
    ap.add_argument("--grep", default="", help="only the origins that contain this")
    ap.add_argument("--profile", help="write a jax.profiler trace of one run here and read its kernels back")
    ap.add_argument("--no-ops", action="store_true", help="skip the operations table")
    ap.add_argument("--hlo-out", help="write the optimised HLO (gzipped text) here")
    ap.add_argument("--unroll", default="", help="the solver's loops unrolled, e.g. fista=5,power=12 "
                    "(kmfjax.control.regression.UNROLL; all=N for every loop)")
    ap.add_argument("--kernel-names", type=int, default=0, help="with --profile: the most frequent kernel names")
    ap.add_argument("--ops-only", action="store_true", help="only the operations table (nothing compiled)")
    ap.add_argument("--qp-iterations", type=int, help="the command regression's FISTA iterations "
                    "(controller.regression.qp_iterations; default: the workload's own)")
    args = ap.parse_args(argv)
    for item in filter(None, args.unroll.split(",")):
        loop, _, n = item.partition("=")
        for name in (regression.UNROLL if loop == "all" else [loop]):
            if name not in regression.UNROLL:
                ap.error(f"--unroll: no loop {name!r}; the loops are {sorted(regression.UNROLL)}")
            regression.UNROLL[name] = int(n)
    cfg, p, c, key = workload(args.overrides, args.batch)
    if args.qp_iterations is not None:
        reg = dataclasses.replace(p.controller.regression, qp_iterations=args.qp_iterations)
        p = dataclasses.replace(p, controller=dataclasses.replace(p.controller, regression=reg))
    B = args.batch
    T = n_iterations(p.controller, p.episode, c.plant.n_joints)
    print(f"device: {device_name()}; jax {jax.__version__}; batch {B}, {T} iterations per episode; "
          f"overrides {args.overrides or 'none'}; qp_iterations {p.controller.regression.qp_iterations}; "
          f"unrolled {regression.UNROLL}", flush=True)
    fn, fargs = episode_program(p, c, key, B)
    if not args.no_ops:
        print("\n1. Operations by origin (jaxpr equations):\n" + op_table(fn, fargs, args.top, args.depth, args.grep), flush=True)
    if args.ops_only:
        return

    t0 = time.perf_counter()
    lowered = fn.lower(*fargs)
    lower_s = time.perf_counter() - t0
    stablehlo = len(re.findall(r"\bstablehlo\.[a-z_]+", lowered.as_text()))
    t0 = time.perf_counter()
    compiled = lowered.compile()
    compile_s = time.perf_counter() - t0
    hlo = compiled.as_text() or ""
    if args.hlo_out:
        with gzip.open(args.hlo_out, "wt") as f:
            f.write(hlo)
    instructions = len(re.findall(r"^\s+\S+ = ", hlo, flags=re.M))
    fusions = len(re.findall(r"^\s+\S+ = \S+ fusion\(", hlo, flags=re.M))
    # What a warm start pays besides its imports: the compiled executable read back (the compilation
    # cache keeps this serialised form).
    payload, in_tree, out_tree = serialize_executable.serialize(compiled)
    t0 = time.perf_counter()
    serialize_executable.deserialize_and_load(payload, in_tree, out_tree)
    load_s = time.perf_counter() - t0
    entry = len(payload)
    cost = compiled.cost_analysis()
    cost = cost[0] if isinstance(cost, (list, tuple)) else (cost or {})
    out = compiled(*fargs)
    jax.block_until_ready(out)
    times = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        out = compiled(*fargs)
        jax.block_until_ready(out)
        times.append(time.perf_counter() - t0)
    run_s = float(np.median(times))
    loops = op_count.launches(hlo)
    # The loop over steps: the entry's loop with the most kernels a trip (a scan, or with engine.early_exit a
    # while loop whose trips are data).
    scan = max(loops["loops"], key=lambda lp: lp["kernels"], default={"kernels": 0, "inner_trips": 0})
    rows = [("StableHLO operations", stablehlo), ("optimised HLO instructions", instructions),
            ("kernels per scan iteration (HLO count)", scan["kernels"]),
            ("inner loop trips per scan iteration", scan["inner_trips"]),
            ("fusions (kernels)", fusions), ("XLA flops (loop bodies once)", f"{cost.get('flops', float('nan')):.3g}"),
            ("XLA bytes accessed (loop bodies once)", f"{cost.get('bytes accessed', float('nan')):.3g}"),
            ("trace + lower s", f"{lower_s:.2f}"), ("compile s", f"{compile_s:.2f}"),
            ("serialised executable MB", f"{entry / 2**20:.2f}"), ("deserialise s", f"{load_s:.2f}"),
            (f"run s (median of {args.repeats} after the first)", f"{run_s:.3f}"), ("episodes/s", f"{B / run_s:.0f}"),
            ("success", f"{float(np.mean(out['success'])):.3f}")]
    print("\n2. The compiled program:")
    for k, v in rows:
        print(f"  {k:<40} {v}")
    if args.profile:
        os.makedirs(args.profile, exist_ok=True)
        with jax.profiler.trace(args.profile, create_perfetto_trace=True):
            jax.block_until_ready(compiled(*fargs))
        k = gpu_kernels(args.profile)
        names = k.pop("names", collections.Counter())
        print("\n3. Profile of one run:", json.dumps(k))
        # With engine.early_exit the loop ends when the batch has finished, after fewer than T iterations: the
        # profile's kernels per iteration need --overrides engine.early_exit=false (a scan of T).
        full = bool(scan.get("trips"))
        for name, count in names.most_common(args.kernel_names):
            print(f"  {count / T:>8.1f} per iteration  {name[:100]}" if full else f"  {count:>8d}  {name[:100]}")
        if k.get("kernels"):
            print((f"  kernels per scan iteration {k['kernels'] / T:.0f}" if full else
                   f"  kernels {k['kernels']} (the loop ended early: per iteration with engine.early_exit=false)")
                  + f"; busy / span {k['busy_s'] / k['span_s']:.1%}; "
                  f"mean kernel {k['summed_s'] / k['kernels'] * 1e6:.1f} us")


if __name__ == "__main__":
    main()
