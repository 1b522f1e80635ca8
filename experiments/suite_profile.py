"""Where the test suite's time goes: the per-test profile that ``KMFJAX_TEST_PROFILE`` writes, summed.

    KMFJAX_TEST_CACHE=fresh KMFJAX_TEST_PROFILE=/tmp/prof.jsonl .venv/bin/python -m pytest
    python experiments/suite_profile.py /tmp/prof.jsonl [--top 30]

Prints the wall time per worker, the tests (setup, call and teardown together) and modules that took
longest with the part of it spent tracing and compiling in the test's own process, and the programs
by XLA's seconds with the number of times each was lowered (the same function name and input shapes in
several workers or tests: a program that the persistent cache or a shared fixture could have served).
"""

from __future__ import annotations

import argparse
import collections
import json


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("profile", help="the JSON-lines file KMFJAX_TEST_PROFILE named")
    ap.add_argument("--top", type=int, default=30, help="rows per table")
    args = ap.parse_args(argv)
    rows = [json.loads(line) for line in open(args.profile)]
    tests, mods, workers = (collections.defaultdict(lambda: [0.0, 0.0, 0.0, 0, 0]) for _ in range(3))
    programs = collections.defaultdict(list)
    for r in rows:
        mod = r["test"].split("::")[0].rsplit("/", 1)[-1].removesuffix(".py")
        for table, key in ((tests, r["test"]), (mods, mod), (workers, r["worker"])):
            t = table[key]
            t[0] += r["wall_s"]; t[1] += r["compile_s"]; t[2] += r["trace_s"]; t[3] += r["programs"]; t[4] += r["cached"]
        for p in r["compiled"]:
            p, sec = (p, None) if isinstance(p, str) else p
            programs[p].append((r["test"], r["worker"], sec or 0.0))

    def table(title, d, top):
        total = sum(v[0] for v in d.values())
        print(f"\n{title} ({len(d)}; {total:.0f} s in all)")
        print(f"{'wall s':>8} {'compile s':>9} {'trace s':>8} {'programs':>8} {'cached':>6}  name")
        for k, v in sorted(d.items(), key=lambda kv: -kv[1][0])[:top]:
            print(f"{v[0]:8.1f} {v[1]:9.1f} {v[2]:8.1f} {v[3]:8d} {v[4]:6d}  {k}")

    table("workers", workers, 64)
    table("modules", mods, args.top)
    table("tests", tests, args.top)
    spent = {p: sum(w[2] for w in where) for p, where in programs.items()}
    print(f"\nprograms by XLA's seconds (compiling or reading back), {len(programs)} distinct, "
          f"{sum(spent.values()):.0f} s in all; {sum(spent[p] for p, w in programs.items() if len(w) > 1):.0f} s of "
          "it on programs lowered more than once")
    for p, sec in sorted(spent.items(), key=lambda kv: -kv[1])[:args.top]:
        where = programs[p]
        print(f"{sec:7.1f} s {len(where):3d}x  {p[:150]}")
        print(f"        in {sorted({w[0].split('::')[-1][:60] for w in where})[:4]}")


if __name__ == "__main__":
    main()
