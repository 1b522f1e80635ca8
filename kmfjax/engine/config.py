"""How episodes are run (``EngineConfig``), how many frames an episode's scan has (``n_iterations``,
``scan_length``), the buckets that budgets and batches are rounded up to, so that nearby ones share a
compiled program (``budget_bucket``, ``chunk_bucket``), and the static key an episode program is compiled for
(``program_config``). The budget is the episode's (``kmfjax.control.episode.EpisodeSettings``).

``kmfjax.engine.rollout`` re-exports ``EngineConfig``, ``n_iterations``, ``scan_length``, ``program_config`` and
``SETTLE_STEPS`` (its users import them from there).
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Literal

from kmfjax._choices import check_choices
from kmfjax.control.registry import extra_steps
from kmfjax.engine.traced import structure
from kmfjax.sim.tracker import check_tracker

__all__ = ["EngineConfig", "n_iterations", "scan_length", "budget_bucket", "chunk_bucket", "program_config", "with_budget",
           "latency_slots", "BUDGET_BUCKETS", "LATENCY_SLOTS", "SETTLE_STEPS"]


@dataclasses.dataclass(frozen=True)
class EngineConfig:
    """How episodes are run.

    ``chunk_size``: episodes per compiled call (a smaller batch runs as the chunk of ``chunk_bucket``, padded);
    ``trace``: keep per-step
    arrays; ``noise_pos`` (m) and ``noise_rot`` (rad): standard deviations of
    the Gaussian tracker noise added to every observed control-point position
    (per axis) and orientation (a random rotation vector per point);
    ``dropout_rate`` and ``dropout_burst``: marker dropouts, the fraction of
    frames a point is missing and the longest run of missing frames
    (``kmfjax.sim.tracker``); all drawn from the episode's own key and passed as
    data (a sweep over them compiles once). ``change_step > 0``: at that step the robot
    becomes ``plant_after`` (``run_episodes``), a mid-episode kinematic change
    that the controller is not told about; ``reset_memory`` empties the KMF
    controller's memory at the change (default: it keeps it). ``devices``:
    spread every chunk's episodes over this many local devices (0: all of
    them), each running the single-device program on its equal share at
    once; the chunk is rounded up to a multiple of the device count.
    Per-episode results do not depend on the device count, the chunk size
    or the batch (episode keys come from the episode index; tested bit for
    bit on a forced 4-device CPU). ``dtype``: the
    controller's arithmetic (``"float64"`` needs JAX's x64 mode, which
    ``experiment.run`` switches on for it; make the plant inside it too, so
    that MJX computes in float64 as well). ``traced_numbers``: the controller's float settings
    are data (``kmfjax.engine.traced``: one program per structure, a sweep over them compiles once);
    ``False`` compiles them in as constants, one program per value (the earlier behaviour, kept
    to measure against: ``experiments/bench.py --startup``). ``lookahead``: in a tracking episode (a task
    with a ``path``, ``kmfjax.engine.tracking``), the controller aims at the path's pose this many
    frames ahead (1: where the command's result is seen); data, not compiled in. ``matmul_precision``:
    how float32 matrix products are computed while the episode and target programs are traced
    (``jax.default_matmul_precision``): ``"highest"`` (default) in float32 on every platform; ``"default"``
    leaves JAX's choice, which on recent NVIDIA GPUs is TensorFloat-32 (a 10-bit mantissa: MJX's
    kinematics and the controllers' regressions then lose about three decimal digits). On a CPU both give
    the same bits (docs/speed.md). ``early_exit``: the loop over steps ends when every episode of the
    chunk has finished (``kmfjax.engine.loop``; traces, tracking, a dynamic plant and a mid-episode
    change always run the whole scan); ``False`` runs the whole scan always (the same results).
    ``latency``: the tracker's frames reach the controller this many control steps late (the controller
    at step ``i`` sees the frame of step ``i - latency``; before the first frames arrive, the start pose);
    data, so a sweep over it compiles once. ``latency_slots``: the frames the compiled program keeps
    (static: one program per value; 0: the smallest of ``LATENCY_SLOTS`` above ``latency``, and none at
    all without latency, today's program); set it to share one program between latencies across
    buckets (a sweep ``latency=0,2,5`` with ``latency_slots=8``). Only what the controller sees is late:
    success is judged on the true poses. ``wait``: the look-then-move tracker model, shared by every
    controller: after each command the episode holds for this many control steps (no command, counted
    against the budget, phase ``HOLD`` in the traces), and the controller then decides on the mean of the
    frames taken after the command (``kmfjax.engine.stages.look``): with ``wait = latency`` every decision
    sees the pose its last command produced, and each step more averages one more frame of tracker noise.
    For a robot at rest once commanded (the kinematic and quasi-static plants), not for a tracking task;
    data (0: no wait; the stage is compiled with every latency buffer, so a program with latency serves every
    wait), and without latency a wait of 0 compiles today's program.
    """

    chunk_size: int = 256
    trace: bool = False
    noise_pos: float = 0.0
    noise_rot: float = 0.0
    dropout_rate: float = 0.0
    dropout_burst: int = 1
    change_step: int = 0
    reset_memory: bool = False
    devices: int = 1
    dtype: Literal["float32", "float64"] = "float32"
    traced_numbers: bool = True
    lookahead: int = 1
    matmul_precision: Literal["highest", "default"] = "highest"
    early_exit: bool = True
    latency: int = 0
    latency_slots: int = 0
    wait: int = 0

    def __post_init__(self):
        check_choices(self, "engine")
        if int(self.chunk_size) < 1:
            raise ValueError(f"engine.chunk_size must be >= 1, got {self.chunk_size}")
        if int(self.devices) < 0:
            raise ValueError(f"engine.devices must be >= 0 (0: every local device), got {self.devices}")
        if int(self.change_step) < 0:
            raise ValueError(f"engine.change_step must be >= 0 (0: no change), got {self.change_step}")
        if int(self.lookahead) < 0:
            raise ValueError(f"engine.lookahead must be >= 0 (frames ahead on a moving target's path), got {self.lookahead}")
        check_tracker(self.noise_pos, self.noise_rot, self.dropout_rate, self.dropout_burst)
        if int(self.latency) < 0:
            raise ValueError(f"engine.latency must be >= 0 (control steps a tracker frame arrives late), got "
                             f"{self.latency}")
        if int(self.latency_slots) < 0 or (self.latency_slots and int(self.latency_slots) <= int(self.latency)):
            raise ValueError(f"engine.latency_slots must be 0 (from the latency) or more than engine.latency "
                             f"({self.latency}) frames, got {self.latency_slots}")
        if int(self.wait) < 0:
            raise ValueError(f"engine.wait must be >= 0 (control steps held after each command), got {self.wait}")


#: The frame buffers a latency is compiled for (``EngineConfig.latency_slots`` 0): the first larger than the latency.
LATENCY_SLOTS = (4, 8, 16, 32, 64)


def latency_slots(engine: "EngineConfig") -> int:
    """The frames an episode program of ``engine`` keeps for its latency (0: no buffer, the program without one)."""
    if engine.latency_slots:
        return int(engine.latency_slots)
    d = int(engine.latency)
    if d == 0:
        return 0
    return next((s for s in LATENCY_SLOTS if s > d), -(-(d + 1) // 64) * 64)


def n_iterations(config, episode, m: int) -> int:
    """Scan length: the episode's budget, the steps the controller of ``config`` takes beyond it (its spec's
    ``extra_steps``: KMF's discovery probes, Broyden's skipped inactive actuators) and a final judgement."""
    return int(episode.budget) + extra_steps(config, m) + 1


#: The budgets a scan is compiled for when the budget is data (``EngineConfig.traced_numbers``): a budget runs
#: as the first of these at least as large (beyond the last, the next multiple of 500). The paper's budgets
#: (150, 300) and the experiments' (40, 250) are buckets themselves, so their runs do no extra iterations.
BUDGET_BUCKETS = (10, 20, 30, 40, 50, 75, 100, 150, 200, 250, 300, 400, 500, 750, 1000)


def budget_bucket(budget: int) -> int:
    """The budget a scan of ``budget`` steps is compiled for: ``BUDGET_BUCKETS``' first ``>= budget``, or the
    next multiple of 500 beyond them. The iterations past the budget's own scan change nothing."""
    budget = int(budget)
    for b in BUDGET_BUCKETS:
        if b >= budget:
            return b
    return -(-budget // 500) * 500


def chunk_bucket(episodes: int) -> int:
    """The batch that ``episodes`` (fewer than a chunk) run as: the first of 2, 3, 4, 6, 8, 12, 16, 24, ...
    (powers of two and 1.5 times them) at least as large, the rest padded: at most a third of it is padding,
    and batches of one bucket share a program. Episodes do not depend on the batch they run in."""
    episodes = max(int(episodes), 2)
    p = 1 << (episodes - 1).bit_length()  # the power of two >= episodes
    return 3 * p // 4 if p >= 4 and 3 * p // 4 >= episodes else p


def with_budget(episode, budget):
    """A copy of ``episode`` (``EpisodeSettings``) with ``budget`` (a static bucket, or the traced budget inside
    the program); the copy bypasses ``__post_init__``, as ``kmfjax.engine.traced`` does."""
    new = copy.copy(episode)
    object.__setattr__(new, "budget", budget)
    return new


def program_config(config, episode, engine: EngineConfig):
    """``(config, episode)``: the static controller settings and episode settings the episode program is
    compiled for (``rollout.compiled_chunk``'s key). With ``engine.traced_numbers``, their ``structure`` (the
    float settings, ``sigma`` among them, are data) with the budget's bucket for the budget (the budget is
    data too: budgets of one bucket share the program); else both as they are."""
    if not engine.traced_numbers:
        return config, episode
    return structure(config), with_budget(structure(episode), budget_bucket(episode.budget))


#: Controller steps a dynamic plant runs on, holding the last command, after the scan: the pose that
#: success is judged on has settled: every scenario's servos stay within 5% of a step command after
#: at most 23 controller steps (``experiments/bench_plant.py --scenarios``: friction 23, soft_servo 15).
SETTLE_STEPS = 25


def scan_length(config, episode, m: int, tracking: bool, settling: bool) -> int:
    """The scan iterations of an episode of ``config`` and ``episode`` (past the opening one): ``budget + 1``
    frames for a tracking task, else ``n_iterations`` and, on a dynamic plant, ``SETTLE_STEPS`` more."""
    return int(episode.budget) + 1 if tracking else n_iterations(config, episode, m) + (SETTLE_STEPS if settling else 0)
