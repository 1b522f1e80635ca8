"""The KMF controller's settings (``KMFConfig``): what each one does and its validation.

The measured effect of each setting is in ``docs/settings.md``; the controller itself is
``kmfjax.control.kmf``.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

from kmfjax.control.episode import check_choices, check_step_size
from kmfjax.control.regression import RegressionConfig

__all__ = ["KMFConfig", "EXPLORE_MARGIN"]

#: ``n_explore=None`` explores this many steps more than there are actuators that move a point.
EXPLORE_MARGIN = 3


@dataclasses.dataclass(frozen=True)
class KMFConfig:
    """Controller settings (hashable: a static argument of the compiled episode).

    The defaults are those of ``controller=kmf`` (for real trackers and servos); ``controller=kmf_paper``
    is the paper's form (``k=12``, ``capacity=64``, ``n_explore=6``, ``n_reexplore=None``,
    ``weights="free"``, ``dither=0``, ``surprise="fixed"``, ``trust="fixed"``). The measurements
    behind both are tabled in docs/settings.md; the mechanisms are described in
    docs/real-conditions.md section 3 and the open choices of the paper in docs/design.md section 3.

    Attributes:
      k: neighbours taken from the memory for each regression (Eqs. 22-23).
      capacity: observations the memory holds (a ring buffer; the oldest is overwritten).
      step_size: how far one step aims, in ``dq_dist``: the intermediate target is
        ``sclerp(q_i, d_f, min(1, step_size / dq_dist(q_i, d_f)))``.
      interpolation: that intermediate target along the screw (``"screw"``, kmfjax's ``sclerp``) or
        with the rotation slerped and the position on the straight line (``"decoupled"``).
      tau: exploration amplitude: an exploration command is uniform in ``[-tau, tau]`` (rad) on
        the actuators that move a point.
      n_explore: exploration steps at the start; ``None``: the actuators that move some point plus
        ``EXPLORE_MARGIN`` (so the random commands span every joint that matters).
      n_reexplore: exploration steps after a discrepancy (a surprise); ``None``: ``n_explore``; 0:
        none (the surprise is then only reported in the traces).
      discrepancy: the discrepancy threshold of the ``"fixed"`` rule, and the floor of the others.
      surprise: the discrepancy test's threshold (``_surprise_threshold``): ``"fixed"``
        (``discrepancy``), ``"spec"`` (grows with the tracker's specified noise and the
        prediction's noise gain) or ``"median"`` (grows with the median of the recent errors).
      surprise_window, surprise_factor: the ``"median"`` rule's number of recent errors kept, and
        the factor on the noise scale of ``"spec"`` and ``"median"``.
      combine: how the points' proposals make one command: ``"mean"`` (Eq. 26, weighted by
        ``h_weights``, default all ones), ``"per_actuator"`` (each actuator the mean over the points
        it moves), ``"end_effector"`` (the last point's alone) or ``"fused"`` (Eq. 29: one
        regression for all points over a shared neighbour set).
      h_weights: ``eta`` of Eq. 26 for ``combine="mean"``, one per control point.
      weights: ``"free"`` (the paper's: weights in the regression's box, ``b = A^T w``) or
        ``"least_norm"`` (the regression runs over commands ``b``, with the weights the least-norm
        ones whose actuation is ``b``, each entry of ``b`` bounded by the trust radius; needs
        ``combine="fused"``; ``kmfjax.control.regression.dqreg_command``).
      lift_ridge: the ridge (relative) of that least-norm lift ``W = A (A^T A + lambda I)^-1``.
      robust: ``"none"`` or ``"huber"`` (Huber weights of the neighbours, by iteratively
        reweighted least squares; needs ``weights="least_norm"``).
      dither: amplitude (rad) of a uniform random offset added to every exploitation command (with
        its least-norm weights, so the prediction is that of the command sent).
      track_dither: the dither of a tracking episode (a moving target, ``Status.tracking``), in place of
        ``dither``: there the error of every frame counts, and the path's own motion excites the
        regression (chosen on training paths: docs/tracking.md).
      track_reexplore: the exploration steps after a discrepancy in a tracking episode, in place of
        ``n_reexplore``: a regression that has stopped predicting on a moving target does not recover
        without new directions in its memory (docs/tracking.md).
      trust: the least-norm command's per-joint bound: ``"fixed"`` (``max_joint_step``) or
        ``"adaptive"`` (multiplied by ``trust_shrink`` after an exploitation step that made the
        summed distance (in a tracking episode: to the targets it aimed at) worse by more than
        ``trust_margin`` times its tracker noise, by
        ``trust_grow`` after one that did not, kept in ``[trust_min, max_joint_step]``).
      max_joint_step: the largest, and the starting, trust radius (rad per joint).
      discovery: how the actuator assignment ``S`` is known: ``"oracle"`` (given by the caller,
        from the simulator) or ``"probe"`` (each actuator moved by ``+probe`` and back, ``2 m``
        steps beyond the budget; a point is assigned the actuator when it moved by more than
        ``probe_threshold`` in ``dq_dist``, Eq. 17).
      probe, probe_threshold: that probe's amplitude (rad) and threshold.
      regression: the regression solver's settings (``RegressionConfig``, the ``regression``
        config group).
      latency: the tracker's latency KMF compensates, in control steps (0: none; static, one program per
        value): a frame shows the pose of ``latency`` steps ago, so KMF pairs each displacement it records
        with the commands that made it (those sent ``latency + 1`` steps before, summed over a lost frame),
        and aims an exploitation step from the pose the commands still in flight (sent, not yet seen) will
        reach, as its neighbours predict it (a Smith predictor). The discrepancy test and the trust region's
        judgement, which compare a step with its result, are off with it. Needs ``discovery="oracle"`` and
        ``weights="least_norm"``. Set it to the tracker's ``engine.latency`` (docs/real-conditions.md).
    """

    k: int = 16
    step_size: float = 0.08
    tau: float = 0.03
    n_explore: int | None = None
    n_reexplore: int | None = 0
    discrepancy: float = 0.02
    capacity: int = 80
    combine: Literal["mean", "per_actuator", "end_effector", "fused"] = "fused"
    h_weights: tuple[float, ...] | None = None
    discovery: Literal["probe", "oracle"] = "oracle"
    probe: float = 0.05
    probe_threshold: float = 1e-4
    regression: RegressionConfig = RegressionConfig()
    weights: Literal["free", "least_norm"] = "least_norm"
    interpolation: Literal["screw", "decoupled"] = "screw"
    max_joint_step: float = 0.1
    lift_ridge: float = 1e-3
    dither: float = 0.01
    track_dither: float = 0.001
    track_reexplore: int = 3
    surprise: Literal["fixed", "median", "spec"] = "spec"
    surprise_window: int = 16
    surprise_factor: float = 4.0
    robust: Literal["none", "huber"] = "none"
    trust: Literal["fixed", "adaptive"] = "adaptive"
    trust_shrink: float = 0.5
    trust_grow: float = 1.5
    trust_min: float = 0.01
    trust_margin: float = 2.0
    latency: int = 0

    def __post_init__(self):
        def bad(key, msg):
            raise ValueError(f"controller.{key} {msg}")

        if int(self.k) < 1:
            bad("k", f"must be >= 1, got {self.k}")
        if int(self.capacity) < 1:
            bad("capacity", f"must be >= 1, got {self.capacity}")
        if int(self.k) > int(self.capacity):
            bad("k", f"({self.k}) must not exceed controller.capacity ({self.capacity})")
        check_step_size(self)
        check_choices(self, "controller")
        if not self.tau >= 0:
            bad("tau", f"(exploration amplitude) must be >= 0, got {self.tau}")
        if self.n_explore is not None and int(self.n_explore) < 0:
            bad("n_explore", f"must be >= 0 (or null: the actuators that move a point + {EXPLORE_MARGIN}), "
                             f"got {self.n_explore}")
        if self.n_reexplore is not None and int(self.n_reexplore) < 0:
            bad("n_reexplore", f"must be >= 0 (or null: n_explore), got {self.n_reexplore}")
        if not self.probe > 0:
            bad("probe", f"must be > 0, got {self.probe}")
        if self.weights == "least_norm" and self.combine != "fused":
            bad("weights", f"'least_norm' needs controller.combine='fused', got {self.combine!r}")
        if not self.max_joint_step > 0:
            bad("max_joint_step", f"must be > 0, got {self.max_joint_step}")
        if not self.lift_ridge > 0:
            bad("lift_ridge", f"must be > 0, got {self.lift_ridge}")
        if not self.dither >= 0:
            bad("dither", f"(exploitation dither amplitude) must be >= 0, got {self.dither}")
        if int(self.track_reexplore) < 0:
            bad("track_reexplore", f"(exploration steps after a discrepancy, tracking) must be >= 0, got {self.track_reexplore}")
        if not self.track_dither >= 0:
            bad("track_dither", f"(the dither of a tracking episode) must be >= 0, got {self.track_dither}")
        if int(self.surprise_window) < 4:
            bad("surprise_window", f"must be >= 4, got {self.surprise_window}")
        if not self.surprise_factor > 0:
            bad("surprise_factor", f"must be > 0, got {self.surprise_factor}")
        if self.robust == "huber" and self.weights != "least_norm":
            bad("robust", "'huber' weighs the neighbours of the least-norm regression: it needs controller.weights='least_norm'")
        if not 0 < self.trust_shrink <= 1:
            bad("trust_shrink", f"must be in (0, 1], got {self.trust_shrink}")
        if not self.trust_grow >= 1:
            bad("trust_grow", f"must be >= 1, got {self.trust_grow}")
        if not 0 < self.trust_min <= self.max_joint_step:
            bad("trust_min", f"must be in (0, controller.max_joint_step = {self.max_joint_step}], got {self.trust_min}")
        if not self.trust_margin >= 0:
            bad("trust_margin", f"must be >= 0, got {self.trust_margin}")
        if int(self.latency) < 0:
            bad("latency", f"(the tracker latency compensated, control steps) must be >= 0, got {self.latency}")
        if int(self.latency) and self.weights != "least_norm":
            bad("latency", f"compensation predicts with the least-norm regression: it needs controller.weights="
                           f"'least_norm', got {self.weights!r}")
        if int(self.latency) and self.discovery != "oracle":
            bad("latency", f"compensation needs controller.discovery='oracle' (probes judge their result at once), "
                           f"got {self.discovery!r}")
