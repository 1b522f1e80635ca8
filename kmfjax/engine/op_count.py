"""A program's operations counted by where they come from: which kmfjax functions (and whether MuJoCo's MJX)
made each equation of its jaxpr.

What XLA compiles, and what a warm start loads back, grows with the number of operations in the program;
what runs grows with how often each runs. ``count(jaxpr)`` gives both: every equation once (``static``) and
as often as it runs in one call (``per_call``: a ``scan`` body counts its length times; a ``while`` body
once, its trip count not being static). ``experiments/cost_analysis.py`` prints the tables;
``tests/test_op_count.py`` checks, for example, that an episode program holds MJX's kinematics once.

``launches(hlo_text)`` reads a *compiled* program (``compiled.as_text()``, XLA's optimised HLO) instead: its
while loops, their trip counts, and the kernels each trip launches (fusions, library calls, copies), nested
loops multiplied out. On a GPU every such kernel of a loop body is launched on every trip, so "kernels per
trip of the outermost loop" (the episode's scan) is what the profiler counts per step; the loop *trips*
per step are the same on every platform, so a CPU can check them (``tests/test_op_count.py``).
"""

from __future__ import annotations

import collections
import os
import re

import jax

__all__ = ["origin", "count", "loop_trips", "launches", "TRANSFORMS"]

_PKG = os.sep + "kmfjax" + os.sep
_MJX = os.sep.join(["mujoco", "mjx"])
#: The origin of equations whose traceback has no kmfjax frame: made by ``vmap`` or autodiff from others.
TRANSFORMS = "(made by vmap or autodiff: no kmfjax frame)"


def origin(eqn, depth: int = 2) -> str:
    """The innermost ``depth`` kmfjax functions on the equation's traceback, ``"file:function < ..."`` (files
    relative to the package, innermost first), prefixed ``"mjx in "`` when MJX's code made it."""
    tb = eqn.source_info.traceback
    frames = [] if tb is None else tb.frames  # innermost first
    ours = [f"{os.path.splitext(f.file_name.split(_PKG, 1)[1])[0]}:{f.function_name}" for f in frames
            if _PKG in f.file_name]
    label = " < ".join(ours[:depth]) or TRANSFORMS
    return ("mjx in " + label) if any(_MJX in f.file_name for f in frames) else label


def _subjaxprs(eqn):
    for v in eqn.params.values():
        for x in (v if isinstance(v, (tuple, list)) else (v,)):
            if isinstance(x, jax.extend.core.ClosedJaxpr):
                yield x.jaxpr
            elif isinstance(x, jax.extend.core.Jaxpr):
                yield x


def count(jaxpr, depth: int = 2) -> tuple[collections.Counter, collections.Counter]:
    """``(static, per_call)``: Counters of ``jaxpr``'s equations (a ``Jaxpr`` or ``ClosedJaxpr``, sub-jaxprs
    included) by ``origin(eqn, depth)``."""
    static, per_call = collections.Counter(), collections.Counter()

    def walk(j, weight):
        for eqn in j.eqns:
            subs = list(_subjaxprs(eqn))
            if not subs:
                o = origin(eqn, depth)
                static[o] += 1
                per_call[o] += weight
                continue
            w = weight * int(eqn.params.get("length", 1)) if eqn.primitive.name == "scan" else weight
            for s in subs:
                walk(s, w)

    walk(getattr(jaxpr, "jaxpr", jaxpr), 1)
    return static, per_call


def _trips(eqn) -> int:
    """The compiled loop's trips of a ``scan`` (its length over its ``unroll``, rounded up; 0 when unrolled
    whole, as XLA then has no loop), or 1 for a ``while`` (its trip count is not static)."""
    if eqn.primitive.name == "scan":
        length, unroll = int(eqn.params["length"]), eqn.params.get("unroll", 1)
        if unroll is True or (not isinstance(unroll, bool) and int(unroll) >= length):
            return 0
        return -(-length // max(int(unroll), 1))
    return 1


def loop_trips(jaxpr) -> tuple[int | None, int]:
    """``(length, trips)`` of ``jaxpr``'s outermost loop (an episode program's loop over steps): its length
    (trips, for a ``scan``; ``None`` for a ``while``, whose trips are data: ``kmfjax.engine.loop``) and the
    trips of the loops nested in one of its trips, multiplied out (a ``while`` counts one trip; an unrolled
    scan none, its body's loops as often as it is unrolled). The same on every platform: what a GPU
    launches per step grows with it (``launches`` counts the kernels themselves)."""

    def inner(j) -> int:
        total = 0
        for eqn in j.eqns:
            subs = list(_subjaxprs(eqn))
            if eqn.primitive.name in ("scan", "while"):
                n = _trips(eqn)
                per = sum(inner(s) for s in subs)
                if n == 0:  # unrolled: the body's loops once per unrolled trip
                    total += int(eqn.params["length"]) * per
                else:
                    total += n * (1 + per) if eqn.primitive.name == "scan" else 1 + per
            elif eqn.primitive.name == "cond":  # under vmap both branches run; else one: the longer
                total += max((inner(s) for s in subs), default=0)
            else:
                total += sum(inner(s) for s in subs)
        return total

    def outer(j):
        for eqn in j.eqns:
            subs = list(_subjaxprs(eqn))
            if eqn.primitive.name in ("scan", "while"):
                length = int(eqn.params["length"]) if eqn.primitive.name == "scan" else None
                return length, sum(inner(s) for s in subs)
            for s in subs:
                found = outer(s)
                if found is not None:
                    return found
        return None

    found = outer(getattr(jaxpr, "jaxpr", jaxpr))
    if found is None:
        raise ValueError("the program has no loop")
    return found


_COMPUTATION = re.compile(r"^(ENTRY )?%?([\w.\-]+) ")
_KERNEL = re.compile(r"\s(fusion|custom-call|copy|while)\(")


def launches(hlo_text: str) -> dict:
    """The loops of a compiled program's optimised HLO (``compiled.as_text()``).

    Returns ``{"entry": kernels outside any loop, "loops": [...]}``, one entry per while loop of the entry
    computation: ``{"trips": its trip count (None if XLA does not know it), "kernels": kernels one trip
    launches, nested loops' included (their trips times their kernels), "inner_trips": the trips of the
    loops nested in one trip}``. A kernel is a fusion, a library call (custom-call) or a copy; a loop's
    condition is one more kernel a trip.
    """
    comps, cur, entry = {}, None, None
    for line in hlo_text.splitlines():
        if line and not line.startswith(" ") and line.rstrip().endswith("{"):
            m = _COMPUTATION.match(line)
            if m:
                cur = m.group(2)
                comps[cur] = []
                entry = cur if m.group(1) else entry
                continue
        if cur is not None and line.startswith("  "):
            comps[cur].append(line)

    def walk(name):
        kernels, trips, loops = 0, 0, []
        for line in comps.get(name, ()):
            m = _KERNEL.search(line)
            if not m:
                continue
            if m.group(1) != "while":
                kernels += 1
                continue
            body = re.search(r"body=%?([\w.\-]+)", line).group(1)
            cond = re.search(r"condition=%?([\w.\-]+)", line).group(1)
            n = re.search(r'known_trip_count"?:\{"n":"(\d+)"', line)
            n = int(n.group(1)) if n else None
            k_body, t_body, _ = walk(body)
            k_cond, t_cond, _ = walk(cond)
            loops.append({"trips": n, "kernels": k_body + k_cond + 1, "inner_trips": t_body + t_cond})
            kernels += (n or 1) * (k_body + k_cond + 1)
            trips += (n or 1) * (1 + t_body + t_cond)
        return kernels, trips, loops

    if entry is None:
        raise ValueError("no ENTRY computation in this HLO text")
    k, _, loops = walk(entry)
    return {"entry": k - sum((lp["trips"] or 1) * lp["kernels"] for lp in loops), "loops": loops}
