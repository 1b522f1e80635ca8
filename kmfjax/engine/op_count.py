"""A program's operations counted by where they come from: which kmfjax functions (and whether MuJoCo's MJX)
made each equation of its jaxpr.

What XLA compiles, and what a warm start loads back, grows with the number of operations in the program;
what runs grows with how often each runs. ``count(jaxpr)`` gives both: every equation once (``static``) and
as often as it runs in one call (``per_call``: a ``scan`` body counts its length times; a ``while`` body
once, its trip count not being static). ``experiments/cost_analysis.py`` prints the tables;
``tests/test_op_count.py`` checks, for example, that an episode program holds MJX's kinematics once.
"""

from __future__ import annotations

import collections
import os

import jax

__all__ = ["origin", "count", "TRANSFORMS"]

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
