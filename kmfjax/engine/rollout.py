"""The batched episode engine: a loop over steps (``kmfjax.engine.loop``), ``vmap`` over episodes.

``run_episodes`` runs one controller configuration on a batch of tasks. Each episode is ``reset`` ->
``scan`` of ``[observe -> controller.step -> actuate]`` for ``budget`` + the controller's ``extra_steps``
+ 1 iterations (so the last command's result is still judged; on a dynamic plant ``SETTLE_STEPS`` more).
On the kinematic and quasi-static plants the scan opens with one more iteration that only actuates by
zero from an unobserved start (``plant.unobserved``), so that the program holds MJX's kinematics (the
settle's physics step) once. Every step goes through ``kmfjax.control.bookkeeping.episode_step``: once
the phase is ``DONE`` the controller state is frozen and the commands are zero (a kinematic plant is no
longer advanced; a dynamic plant's servos settle on the last command to the end of the scan, and
success is judged on the settled pose). The step's stages are ``kmfjax.engine.stages``. Episodes are
``vmap``-ed and each chunk is ``jit``-compiled once per (configuration, plant, chunk size; the last chunk
padded), split over several local devices with ``EngineConfig.devices``; episode ``i`` uses the key
``fold_in(key, i)``, so its result does not depend on the batch or chunk it runs in. The controller sees
only ``plant.observe`` (poses); joint positions are read for traces only.
"""

from __future__ import annotations

import concurrent.futures
import dataclasses
import functools
import time

import jax
import jax.numpy as jnp
import numpy as np

from kmfjax.engine import program_store
from kmfjax.engine.jax_settings import matmul_precision
from kmfjax.dq import dq_dist
from kmfjax.control.episode import DONE, EpisodeSettings
from kmfjax.sim.plant import Plant, actuate, joint_positions, observe, reset, unobserved
from kmfjax.control.bookkeeping import default_idle_info, episode_step, start_tracking
from kmfjax.engine.inputs import check_latency, check_targets, episode_devices, model_aux, oracle_assignment, stack_plants  # noqa: F401  (part of this module's API)
from kmfjax.control.registry import build, needs_model, needs_S, spec_of
from kmfjax.engine.traced import numbers, with_numbers
from kmfjax.engine.tracking import check_paths, tracking_errors
from kmfjax.engine.loop import EPISODES_AXIS, episode_loop
from kmfjax.engine.config import (SETTLE_STEPS, EngineConfig, chunk_bucket, latency_slots, n_iterations, program_config,  # noqa: F401  (part of
                                  scan_length, with_budget)  # this module's API)
from kmfjax.sim.targets import Task
from kmfjax.engine import stages

__all__ = ["EngineConfig", "run_episodes", "episode_fn", "compiled_chunk", "program_config", "episode_devices", "oracle_assignment", "stack_plants",
           "check_targets"]


def episode_fn(config, episode, trace: bool, change: bool = False, early_exit: bool = True, axis_name=None,
               delay_slots: int = 0, wait: bool = False):
    """``(plant, task, key, S, model, extra) -> results`` for one episode (pure; vmap it).

    ``config``: a registered controller's settings (``kmfjax.control.registry``); the engine uses only its
    ``Controller`` interface. ``episode``: the episode's settings (``EpisodeSettings``: ``sigma``, ``budget``,
    ``confirm``), which the engine and the controller it builds share. ``model`` is the plant a model-based controller (DLS) believes in; the
    others are not given it. ``extra``: ``noise (2,)`` and ``dropout (2,)`` (the tracker, see
    ``kmfjax.sim.tracker``) and, with ``change``, ``after`` (the plant from step
    ``change_step`` on), ``change_step`` and ``reset_memory`` (bool: the controller's
    ``on_change`` resets at the change; KMF empties its memory). A controller's ``report`` adds its own
    results (KMF: ``memory_size``, the observations in its memory at the end). Success needs the controller to
    stop on "reached" *and* the true distances (without tracker noise) to be
    within ``sigma``. A non-finite true pose (the plant failed) ends the episode as
    ``numerical`` (a missing tracker frame does not).

    ``config`` and ``episode`` may be structures (``kmfjax.engine.traced.structure``): their float settings then come from
    ``extra["numbers"]`` and ``extra["episode"]`` (path -> array), so one compiled program serves every value of
    them. With ``extra["budget"]`` (an int), ``episode.budget`` is the scan's bucket (``budget_bucket``) and the budget
    itself is that number: from the scan iteration where the budget's own scan would have ended on, nothing
    changes (the controller's state is held, no command is sent, the plant is not advanced), so the results
    are those of a scan of the budget's own length, and ``run_episodes`` cuts the traces to it.
    ``early_exit``: end the loop when the episode has finished, unless a step after it is wanted (``loop``).
    ``axis_name``: the name of the ``vmap`` axis the episodes run under (``compiled_chunk``'s), so that the
    loop ends when all of them have finished without being batched itself (``kmfjax.engine.loop``).
    ``delay_slots``: the tracker frames the episode keeps (``kmfjax.engine.config.latency_slots``); with them the
    controller sees the frame ``extra["latency"]`` steps old (``stages.delayed``); 0: no buffer.
    ``wait``: the look-then-move stage (``EngineConfig.wait``, ``stages.wait_frame``; compiled with every latency
    buffer, where a wait of 0 is the episode without it).
    """
    static, static_episode = config, episode

    def run(plant: Plant, task: Task, key: jax.Array, S: jax.Array, model: Plant, extra: dict):
        config = with_numbers(static, extra["numbers"]) if extra.get("numbers") else static
        episode = with_numbers(static_episode, extra["episode"]) if extra.get("episode") else static_episode
        bucketed = extra.get("budget") is not None
        if bucketed:
            episode = with_budget(episode, extra["budget"])
        ctrl = build(config, episode)
        with_model = needs_model(config)
        n, m = plant.n_points, plant.n_joints
        # A kinematic or quasi-static plant starts unobserved and the scan opens with an extra iteration (-1)
        # that actuates by zero, computing the start pose with the loop's own kinematics (or settle), and whose
        # controller step is discarded: MJX's kinematics (the settle's physics step) is then compiled once in
        # the program, not twice (reset and actuate). The other plants start from ``reset``.
        lead = plant.kind.opening
        ps = unobserved(plant, task.start_q) if lead else reset(plant, task.start_q)
        nkey = jax.random.fold_in(key, 0x7E4)  # tracker noise; the controller keeps ``key``
        dkey = jax.random.fold_in(key, 0xD0)  # dropouts
        # A late tracker shows the robot moving for `latency` frames after it stopped, as servos that settle
        # do: every controller then confirms success on held frames that must all be inside (the shared rule).
        settles = (plant.settles | (extra["latency"] > 0)) if delay_slots else plant.settles
        cs = ctrl.init(key, n, m, S, extra["noise"], settles)
        tracking = task.path is not None
        if tracking:
            cs = start_tracking(cs)

        def plant_at(i):  # the scenario's robot at step i
            return stages.scenario_plant(plant, i, extra["after"], extra["change_step"]) if change else plant

        # Servos keep tracking the last command after a controller stops: a dynamic plant runs on
        # (holding) until the end of the scan and for SETTLE_STEPS more, and success is judged on
        # the settled pose. A kinematic plant is at rest the moment it is commanded.
        settling = plant.settles and not tracking

        def goal(i):  # (aim, want): what step i aims at, and what it is judged on
            return stages.goal(task.targets, task.path, i, extra["lookahead"] if tracking else None)

        T = scan_length(static, static_episode, m, tracking, settling)  # the compiled scan (the bucket's, where budgets are data)
        # The scan of this episode's own budget: the iterations from it on change nothing.
        T_own = T - static_episode.budget + extra["budget"] if bucketed else T


        def body(carry, i):
            ps, cs, left, fault, at_stop, frames, waited = carry
            first = (i < 0) if lead else jnp.asarray(False)  # the opening iteration: it only computes the start pose
            past = (i >= T_own) if bucketed else jnp.asarray(False)  # beyond the budget's own scan
            pl = plant_at(i)
            if change and ctrl.on_change is not None:
                cs = ctrl.on_change(cs, extra["reset_memory"] & (i == extra["change_step"]))
            true_obs = observe(pl, ps)
            fault = fault | (~jnp.all(jnp.isfinite(true_obs)) & ~first)
            obs, lost, left = stages.tracker_frame(true_obs, i, left, nkey, dkey, extra["noise"], extra["dropout"],
                                                   first if lead else None)
            frame = obs  # this step's tracker frame
            if delay_slots:  # the controller sees the frame of `latency` steps ago
                obs, frames = stages.delayed(frames, obs, extra["latency"], i == 0)  # step 0: the first frame seen
                lost = jnp.any(jnp.isnan(obs), axis=-1)
            aux = model_aux(pl, model, ps) if with_model else None
            aim, want = goal(i)
            if wait:  # hold after a command; then decide on the mean of the frames taken since
                obs, waiting, waited = stages.wait_frame(waited, obs, extra["latency"] if delay_slots else 0, extra["wait"],
                                                         (cs.status.steps < episode.budget) & ~first)
            cs_new, b, info = episode_step(ctrl, cs, obs, aim, aux, episode.budget)
            if wait:
                cs_new, b, info = stages.wait_hold(waiting, cs, cs_new, b, info, ctrl.idle_info or default_idle_info)
            # A plant that failed: the episode stops where it is (reported as numerical). The opening
            # iteration keeps the controller's state and sends nothing.
            cs_new, b = stages.hold(fault | first | past, cs, cs_new, b)
            true_dist = dq_dist(true_obs.astype(want.dtype), want)
            at_stop = jnp.where((cs_new.status.phase == DONE) & (cs.status.phase != DONE), true_dist, at_stop)
            moving = ((cs_new.status.phase != DONE) | settling) & ~fault & ~past
            ps = stages.advance(ps, actuate(pl, ps, b, first), moving)
            if wait:
                waited = stages.after_command(waited, jnp.any(b != 0) & moving)
            out = {}
            if tracking:  # the tracking error of every step, on the true poses
                out["track"] = tracking_errors(true_obs.astype(want.dtype), want, true_dist)
            if trace:
                out = {**out, **{k: v for k, v in info.items() if k != "done"},
                       "phase": jnp.where(fault, DONE, info["phase"]).astype(jnp.int32),
                       "q": joint_positions(pl, ps), "b": b, "lost": lost, "obs": obs,
                       "true_dist": true_dist, **({"frame": frame} if delay_slots else {})}
                out.update(plant.kind.trace_columns(pl, ps))  # the mode's own (a tendon robot's backbone)
                if tracking:  # the path and the true poses, for pictures
                    out["target"], out["pose"] = want, true_obs.astype(want.dtype)
            return (ps, cs_new, left, fault, at_stop, frames, waited), out

        left0, at_stop0 = jnp.zeros((n,), jnp.int32), jnp.full((n,), jnp.inf, task.targets.dtype)
        frames0 = jnp.zeros((delay_slots, n, 8), task.targets.dtype) if delay_slots else None
        waited0 = stages.init_wait(n, task.targets.dtype) if wait else None

        def finished(carry, i):  # nothing changes from here on; traces, tracking, settling, a change go on
            _, cs, _, fault, _, _, _ = carry
            return (cs.status.phase == DONE) | fault | ((i >= T_own) if bucketed else jnp.asarray(False))

        (ps, cs, _, fault, at_stop, _, _), tr = episode_loop(
            body, (ps, cs, left0, jnp.asarray(False), at_stop0, frames0, waited0), -1 if lead else 0, T,
            finished if early_exit and not (trace or tracking or settling or change) else None, axis_name)
        if lead:  # the opening iteration's rows
            tr = jax.tree_util.tree_map(lambda x: x[1:], tr)
        # The true distances of every point to its target (no tracker noise), on the robot
        # as it is at the end.
        final = dq_dist(observe(plant_at(T_own), ps).astype(task.targets.dtype), goal(T_own)[1])
        st = cs.status
        success, reason = stages.judge(st, final, at_stop, episode.sigma, fault, tracking)
        res = {
            "success": success,
            "steps": st.steps,
            "explore_steps": st.explore_steps,
            "discovery_steps": st.discovery_steps,
            "reason": reason,
            "final_dist": final,
            "final_q": joint_positions(plant, ps),
            "S": S,  # the oracle's; a controller that finds its own reports it (KMF's probe discovery)
        }
        res.update(plant.kind.results(plant, ps))  # the mode's own (the settles that did not finish)
        if ctrl.report is not None:
            res.update(ctrl.report(cs))
        if tracking:
            res["track"] = tr.pop("track")
        if trace:
            res["trace"] = tr
        return res

    return run


def compiled_chunk(config, episode, trace: bool, plant_batched: bool = False, change: bool = False,
                   early_exit: bool = True, delay_slots: int = 0, wait: bool = False):
    """The jitted, vmapped (over ``EPISODES_AXIS``) episode program of ``config`` and ``episode`` (``episode_fn``),
    memoised per (config, episode, trace, batched plant, change, early exit, delay slots, wait stage): ``fn(plant,
    tasks, keys, S, model, extra)``. ``compiled_chunk.cache_info()`` tells how many configurations this process has
    built programs for."""
    return _compiled_chunk(config, episode, bool(trace), bool(plant_batched), bool(change), bool(early_exit),
                           int(delay_slots), bool(wait))


@functools.lru_cache(maxsize=32)
def _compiled_chunk(config, episode, trace: bool, plant_batched: bool, change: bool, early_exit: bool,
                    delay_slots: int = 0, wait: bool = False):
    ep = episode_fn(config, episode, trace, change, early_exit, EPISODES_AXIS, delay_slots, wait)
    pa = 0 if plant_batched else None
    extra_axes = {"noise": None, "dropout": None, "numbers": None, "episode": None, "lookahead": None, "budget": None,  # lookahead: tracking only
                  **({"latency": None} if delay_slots else {}), **({"wait": None} if wait else {}),
                  **({"after": pa, "change_step": None, "reset_memory": None} if change else {})}
    return jax.jit(jax.vmap(ep, in_axes=(pa, 0, 0, None, None, extra_axes), axis_name=EPISODES_AXIS))


compiled_chunk.cache_info = _compiled_chunk.cache_info  # one key per program, however the call is written


def run_episodes(
    plant: Plant,
    tasks: Task,
    config,
    key: jax.Array,
    S=None,
    engine: EngineConfig = EngineConfig(),
    first_index: int = 0,
    progress=None,
    plant_batched: bool = False,
    model: Plant | None = None,
    plant_after: Plant | None = None,
    episode: EpisodeSettings = EpisodeSettings(),
) -> dict[str, np.ndarray]:
    """Run ``len(tasks)`` episodes; returns NumPy arrays with a leading episode axis.

    Args:
      plant: the plant (shared by all episodes).
      tasks: a batch of tasks, arrays ``(B, ...)``.
      config: the controller settings (an instance of a registered controller's config class,
        ``kmfjax.control.registry``).
      key: the run's key; episode ``i`` uses ``fold_in(key, first_index + i)``.
      S: ``(n, m)`` oracle assignment (``discovery="oracle"``).
      engine: chunk size and tracing.
      progress: optional callable ``(episodes_done, total)`` after each chunk.
      plant_batched: ``plant`` carries one robot variant per episode
        (``stack_plants``); its arrays have the leading axis ``B``.
      model: the plant a model-based controller (its spec's ``needs_model``, e.g. DLS) uses for its
        Jacobian (default: the true ``plant``); give the nominal robot's
        plant to study a mis-specified model. Ignored by the others.
      plant_after: with ``engine.change_step > 0``, the robot from that step
        on (same structure as ``plant``, e.g. a longer link).
      episode: the episode's settings (``EpisodeSettings``): the success threshold ``sigma``, the step
        ``budget`` and the ``confirm`` frames, the same for every controller.

    Returns:
      ``success (B,)``, ``steps (B,)``, ``explore_steps``, ``discovery_steps``,
      ``reason (B,)`` (index into ``episode.REASONS``), ``final_dist (B, n)``,
      ``final_q (B, m)`` (joint positions at the end, for plots only),
      ``S (B, n, m)``, ``wall_s (B,)`` (the chunk's wall time shared out), and
      with tracing ``trace`` arrays ``(B, T, ...)``.
    """
    B = int(tasks.start_q.shape[0])
    if B < 1:
        raise ValueError("run_episodes needs at least one task")
    n, m = plant.n_points, plant.n_joints
    if tasks.targets.shape[1:] != (n, 8) or tasks.start_q.shape[1:] != (m,):
        raise ValueError(
            f"tasks must have targets (B, {n}, 8) and start_q (B, {m}) for this plant, "
            f"got {tasks.targets.shape} and {tasks.start_q.shape}"
        )
    check_targets(tasks.targets)
    check_latency(engine.latency, episode.confirm)
    if tasks.path is not None:
        check_paths(tasks.path, B, n, int(episode.budget) + 1)
    dtype = jnp.dtype(engine.dtype)
    if dtype == jnp.float64 and not jax.config.jax_enable_x64:
        raise ValueError("engine.dtype='float64' needs JAX's x64 mode: run inside `with jax.enable_x64(True):` "
                         "(experiment runs do this) and make the plant there too")
    tasks = dataclasses.replace(tasks, targets=np.asarray(tasks.targets).astype(dtype),
                                path=None if tasks.path is None else np.asarray(tasks.path).astype(dtype))
    if needs_S(config):
        if S is None:
            raise ValueError("this controller needs S (the oracle assignment): use engine.oracle_assignment(robot, plant)")
        S = np.asarray(S, dtype)
    else:
        S = np.zeros((n, m), dtype)
    devices = episode_devices(engine.devices)
    D = len(devices)
    chunk = min(int(engine.chunk_size), chunk_bucket(B))  # a small batch runs as its bucket, padded
    chunk = -(-chunk // D) * D  # a multiple of the device count
    # At least 2 episodes per device: XLA compiles a batch of one differently (the batch axis is
    # squeezed away) and its episodes would differ from the same episodes in any larger batch
    # in the last bits, which the closed loop amplifies. A lone episode runs beside a copy.
    chunk = max(chunk, 2 * D)
    if plant_batched:
        sizes = {x.shape[0] for x in jax.tree_util.tree_leaves(plant)}
        if sizes != {B}:
            raise ValueError(f"a batched plant must have one variant per task ({B}), got leading sizes {sorted(sizes)}")
    if needs_model(config) and model is None:
        if plant_batched:
            raise ValueError(f"controller {spec_of(config).name!r} with per-episode robot variants needs model= "
                             "(the plant it believes in)")
        model = plant
    if not needs_model(config):
        model = None
    change = int(engine.change_step) > 0
    if change != (plant_after is not None):
        raise ValueError("engine.change_step > 0 and plant_after go together (the robot after the change)")
    if change:
        shapes = lambda p: [np.shape(x) for x in jax.tree_util.tree_leaves(p)]  # noqa: E731
        if shapes(plant_after) != shapes(plant):
            raise ValueError("plant_after must have the structure of plant (same robot topology, sites and mode)")
    # One program per structure: the float settings are data (kmfjax.engine.traced), so a sweep over them
    # compiles once.
    static, static_episode = program_config(config, episode, engine)
    slots = latency_slots(engine)
    # The variant names the program; one without a latency buffer or wait stage keeps the key it had before they
    # existed. The wait stage comes with every latency buffer, so that one program serves a sweep over the wait.
    wait = int(engine.wait) > 0 or slots > 0
    variant = (bool(engine.trace), bool(plant_batched), change, bool(engine.early_exit), *((slots, True) if wait else ()))
    fn = compiled_chunk(static, static_episode, *variant)
    # The inputs are made on the host (NumPy): a conversion on the device would compile a small program.
    values = {k: np.asarray(v, dtype) for k, v in numbers(config).items()} if engine.traced_numbers else {}
    episode_values = {k: np.asarray(v, dtype) for k, v in numbers(episode).items()} if engine.traced_numbers else {}
    extra = {"numbers": values, "episode": episode_values,
             "noise": np.asarray([engine.noise_pos, engine.noise_rot], dtype),
             "dropout": np.asarray([engine.dropout_rate, engine.dropout_burst], dtype),
             "lookahead": np.int32(engine.lookahead),
             "budget": np.int32(episode.budget) if engine.traced_numbers else None,
             **({"latency": np.int32(engine.latency)} if slots else {}), **({"wait": np.int32(engine.wait)} if wait else {})}
    tracking, settling = tasks.path is not None, plant.settles and tasks.path is None
    frames = scan_length(config, episode, m, tracking, settling)
    outs = []
    done = 0
    per = chunk // D
    for start in range(0, B, chunk):
        stop = min(start + chunk, B)
        idx = np.arange(start, start + chunk)
        idx_clamped = np.minimum(idx, B - 1)  # pad the last chunk by repeating its last task
        keys = jax.vmap(lambda i: jax.random.fold_in(key, i))(jnp.asarray(first_index + idx))
        t0 = time.perf_counter()

        # Several devices: each runs the single-device program on its slice of the chunk, so
        # per-episode results are the same as on one device (a shard_map or GSPMD program
        # rounds differently). Dispatch is asynchronous, so the devices run at once; the
        # first chunk compiles the program for every device, in threads, at once. Slices go
        # through host memory: inputs that are all uncommitted arrays give one compiled
        # function whether the tasks came from a jit (committed) or not.
        def dispatch(d):
            dev, part = devices[d], idx_clamped[d * per:(d + 1) * per]

            def put(tree):
                return tree if D == 1 else jax.device_put(tree, dev)

            def take(tree):
                return put(jax.tree_util.tree_map(lambda x: np.asarray(x)[part], tree))

            ex = dict(extra)
            if change:
                ex["after"] = take(plant_after) if plant_batched else plant_after
                ex["change_step"] = np.int32(engine.change_step)
                ex["reset_memory"] = np.bool_(engine.reset_memory)
            pl = take(plant) if plant_batched else put(plant)
            args = (pl, take(tasks), put(keys[d * per:(d + 1) * per]), put(S), put(model), put(ex))
            with matmul_precision(engine.matmul_precision):  # per thread: each device's thread traces its own
                if D == 1:  # a stored program, when there is one, neither traces nor compiles
                    return program_store.call("episodes", (static, static_episode, *variant), fn, args)
                return fn(*args)

        if D == 1:
            pending = [dispatch(0)]
        else:
            with concurrent.futures.ThreadPoolExecutor(D) as pool:
                pending = list(pool.map(dispatch, range(D)))
        res = jax.tree_util.tree_map(lambda *xs: np.concatenate(xs, axis=0), *[jax.device_get(r) for r in pending])
        wall = time.perf_counter() - t0
        keep = stop - start
        res = jax.tree_util.tree_map(lambda x: np.asarray(x)[:keep], res)
        for k in ("trace", "track"):  # the steps of the budget's own scan (the bucket's are longer)
            if k in res:
                res[k] = jax.tree_util.tree_map(lambda x: x[:, :frames], res[k])
        res["wall_s"] = np.full(keep, wall / chunk)
        outs.append(res)
        done += keep
        if progress is not None:
            progress(done, B)
    return jax.tree_util.tree_map(lambda *xs: np.concatenate(xs, axis=0), *outs)
