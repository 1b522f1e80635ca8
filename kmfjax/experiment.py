"""One experiment run from a composed config: validate, run every cell, write the results.

A run is a grid of **cells**: every control-point arrangement
(``cfg.arrangements``, or the robot's own sites) x every enabled-joint count
(``cfg.dofs``, or ``plant.n_enabled``) x every task (the random targets, or
each of ``task.names``); each cell runs ``cfg.episodes`` episodes.

Keys: with ``key = jax.random.key(cfg.seed)``, random target ``i`` comes from
``fold_in(fold_in(key, 0), i)`` and the controller of episode ``i`` from
``fold_in(fold_in(key, 1), i)``, in every cell: the arrangements and DOF
settings of one run see the same target joint vectors and the same
exploration noise (paired comparisons), and no result depends on the batch
or chunk an episode ran in.

Output (in ``out_dir``):

- ``episodes.parquet``: one row per episode: ``EPISODE_COLUMNS``,
  ``final_dist_<i>`` per control point, and ``final_q<j>`` / ``target_q<j>``
  (the joint positions at the end and those that made the targets, for
  plots; the controller never sees either);
- ``steps.parquet`` when ``engine.trace`` is on: one row per (episode, step,
  point): ``cell``, ``episode``, ``step``, ``point``, ``distance``,
  ``phase``, ``q0..q{m-1}``;
- ``summary.json``: the whole run and every cell (success rate with a Wilson
  95% interval, step quantiles, failure reasons, throughput) and, where
  ``cfg.paper`` is set, the comparison with the paper;
- ``config.yaml``: the resolved config (Hydra also keeps its own snapshot in
  ``.hydra/``);
- ``manifest.json``: the run's fingerprint and one record per chunk of
  ``engine.chunk_size`` episodes. While the run is in progress every finished
  chunk is also in ``chunks/``, so that a killed run, run again into the same
  directory (``hydra.run.dir=...``), computes only what is missing
  (``kmfjax.run_store``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib
import json
import logging
import time
import typing
from pathlib import Path

import jax
import numpy as np
import pandas as pd
from omegaconf import DictConfig, OmegaConf

from . import robots
from . import registry
from .registry import build
from .engine import EngineConfig, episode_devices, oracle_assignment, run_episodes
from .paper import cell_stats, format_table, paper_table, points_table
from .plant import PlantConfig, make_plant
from .results import episodes_frame, steps_frame
from .run_store import Chunk, RunLocked, RunStore, atomic_write, is_complete, run_lock
from .schema import PAPER_RESULTS, ConfigError
from .targets import TASK_JOINTS, named_task, random_tasks, stack_tasks

__all__ = ["Cell", "CellInputs", "Plan", "plan", "cell_inputs", "run", "use_compilation_cache", "EPISODE_COLUMNS",
           "CONTROLLERS"]

log = logging.getLogger("kmfjax")

#: The built-in controllers (``kmfjax.registry.names()`` lists every registered one).
CONTROLLERS = ("kmf", "broyden", "dls")
EPISODE_COLUMNS = (
    "experiment", "scenario", "robot", "controller", "seed", "cell", "arrangement", "points", "n_points", "dof", "task",
    "target_id", "episode", "success", "steps", "explore_steps", "discovery_steps", "failure_reason",
    "final_dist_max", "wall_s", "sigma", "budget", "noise_pos", "noise_rot", "dropout_rate",
)


@dataclasses.dataclass(frozen=True)
class Cell:
    """One setting of a run: ``arrangement`` name, control-point ``sites``, ``dof`` joints enabled, ``task``."""

    index: int
    arrangement: str
    sites: tuple[str, ...]
    dof: int
    task: str


@dataclasses.dataclass(frozen=True)
class Plan:
    """A validated run: controller settings, plant settings, the robots per arrangement and the cells."""

    controller: object  # KMFConfig, BroydenConfig or DLSConfig
    plant: PlantConfig
    robots: dict
    cells: tuple[Cell, ...]
    engine: EngineConfig
    models: dict  # arrangement -> the robot a model-based controller believes in (the nominal one)
    after: dict  # arrangement -> the robot after a mid-episode change (empty without one)


def _fail(key: str, msg: str):
    raise ConfigError(f"{key}: {msg}")


def _wrap(key: str, fn, *args, **kwargs):
    """Call ``fn``; a ``ValueError`` becomes a ``ConfigError`` that starts with ``key``."""
    try:
        return fn(*args, **kwargs)
    except ConfigError:
        raise
    except ValueError as e:
        msg = str(e)
        # Messages that already name their key (robot.dh[2].a, ...) keep it.
        raise ConfigError(msg if msg.startswith((key, "robot.")) else f"{key}: {msg}") from None


_ROBOTS: dict = {}


def _robot(spec: dict, sites: list):
    """``robots.make(spec, sites)``, memoised: runs of one process share the robot and so the compiled episodes.

    (The MJX model's static metadata is compared by identity when JAX looks up
    a compiled function, so a new ``Robot`` per run would compile again.)
    """
    key = (json.dumps(spec, sort_keys=True, default=str), tuple(sites))
    if key not in _ROBOTS:
        _ROBOTS[key] = robots.make(spec, sites=list(sites))
    return _ROBOTS[key]


def _container(node):
    return OmegaConf.to_container(node, resolve=True) if isinstance(node, DictConfig) else dict(node)


def plan(cfg) -> Plan:
    """Validate ``cfg`` (a composed ``RunSchema``) and build everything but the compiled code.

    Raises ``ConfigError`` naming the offending key.
    """
    if int(cfg.episodes) < 1:
        _fail("episodes", f"must be >= 1, got {cfg.episodes}")
    if not float(cfg.sigma) > 0:
        _fail("sigma", f"(success threshold) must be > 0, got {cfg.sigma}")
    if int(cfg.budget) < 1:
        _fail("budget", f"(step budget) must be >= 1, got {cfg.budget}")
    if int(cfg.confirm) < 1:
        _fail("confirm", f"(held frames averaged before success) must be >= 1, got {cfg.confirm}")
    if cfg.paper is not None and cfg.paper not in PAPER_RESULTS:
        _fail("paper", f"must be one of {list(PAPER_RESULTS)} or null, got {cfg.paper!r}")
    controller = _controller_config(cfg)
    sc = cfg.scenario
    if int(sc.change_step) < 0:
        _fail("scenario.change_step", f"must be >= 0 (0: the robot is changed from the start), got {sc.change_step}")
    if int(sc.change_step) > 0 and float(sc.link_factor) == 1.0:
        _fail("scenario.change_step", "a mid-episode change needs scenario.link_factor != 1")
    engine = _wrap("engine", EngineConfig, chunk_size=int(cfg.engine.chunk_size), trace=bool(cfg.engine.trace),
                   noise_pos=float(cfg.engine.noise_pos), noise_rot=float(cfg.engine.noise_rot),
                   dropout_rate=float(cfg.engine.dropout_rate), dropout_burst=int(cfg.engine.dropout_burst),
                   change_step=int(sc.change_step), reset_memory=bool(sc.reset_memory),
                   devices=int(cfg.engine.devices), dtype=str(cfg.engine.dtype))
    _wrap("engine.devices", episode_devices, engine.devices)
    plant_cfg = _wrap("plant", PlantConfig, **_container(cfg.plant))

    spec = {k: v for k, v in _container(cfg.robot).items() if v is not None}
    true_spec = _changed_spec(spec, cfg.scenario)
    arrangements = _container(cfg.arrangements) or {"robot": list(spec.get("sites") or ["end"])}
    robots_by, models, after = {}, {}, {}
    mid = int(cfg.scenario.change_step) > 0
    for arr, sites in arrangements.items():
        if not sites:
            _fail(f"arrangements.{arr}", "needs at least one control-point site")
        key = f"arrangements.{arr}" if cfg.arrangements else "robot.sites"
        models[arr] = _wrap(key, _robot, spec, list(sites))
        changed = _wrap(key, _robot, true_spec, list(sites))
        robots_by[arr] = models[arr] if mid else changed
        if mid:
            after[arr] = changed
    m = next(iter(robots_by.values())).n_joints
    dofs = list(cfg.dofs) or [m if plant_cfg.n_enabled is None else int(plant_cfg.n_enabled)]
    key_dof = "dofs" if cfg.dofs else "plant.n_enabled"
    for d in dofs:
        if not 1 <= int(d) <= m:
            _fail(key_dof, f"enabled-joint count must be between 1 and {m} (robot {spec.get('name')!r} has {m} joints), got {d}")

    t = cfg.task
    if t.kind == "random":
        if not float(t.q_range) >= 0:
            _fail("task.q_range", f"must be >= 0, got {t.q_range}")
        if int(t.candidates) < 1:
            _fail("task.candidates", f"must be >= 1, got {t.candidates}")
        tasks = ["random"]
    elif t.kind == "named":
        tasks = list(t.names)
        if not tasks:
            _fail("task.names", "a named task needs at least one name")
        for nm in tasks:
            if nm not in TASK_JOINTS:
                _fail("task.names", f"unknown task {nm!r}; built-in tasks are {sorted(TASK_JOINTS)}")
            if len(TASK_JOINTS[nm]) != m:
                _fail("task.names", f"task {nm!r} is defined for a {len(TASK_JOINTS[nm])}-joint robot; "
                      f"robot {spec.get('name')!r} has {m}")
    else:
        _fail("task.kind", f"must be 'random' or 'named', got {t.kind!r}")

    cells = []
    for arr, robot in robots_by.items():
        for d in dofs:
            for task in tasks:
                cells.append(Cell(len(cells), arr, tuple(robot.sites), int(d), task))
    return Plan(controller, plant_cfg, robots_by, tuple(cells), engine, models, after)


def _hashable(value):
    """Lists from YAML as tuples: a controller config is a static (hashed) argument of the compiled episode."""
    return tuple(_hashable(v) for v in value) if isinstance(value, list) else value


def _controller_config(cfg):
    """The registered controller's config (``kmfjax.registry``) from ``cfg.controller``, the shared top-level
    keys and its config groups. A key that the controller does not have fails naming it (the built-in
    controllers' schemas already refuse it when Hydra composes; a controller of one's own is checked here)."""
    if cfg.controller is None:
        _fail("controller", "no controller chosen: controller=<name> (one of the files in conf/controller)")
    c = _container(cfg.controller)
    name = c.pop("name", None)
    c.pop("label", None)
    module = c.pop("module", None)
    if module:
        try:
            importlib.import_module(str(module))
        except ImportError as e:
            _fail("controller.module", f"cannot import {module!r} (the module that registers controller "
                                       f"{name!r}): {e}")
    try:
        spec = registry.get(str(name))
    except KeyError:
        _fail("controller.name", f"unknown controller {name!r}; available: {registry.names()}"
                                 + ("" if module else " (a controller of one's own: set controller.module to "
                                                      "the module that registers it)"))
    own = spec.settings()
    for k in sorted(c):
        if k not in own:
            _fail(f"controller.{k}", f"is not a setting of controller {spec.name!r} (set to {c[k]!r}); its "
                                     f"settings: {sorted(own)}")
    hints = typing.get_type_hints(spec.config)
    groups = {g: _wrap(g, hints[g], **_container(cfg[g])) for g in spec.groups}
    settings = {k: _hashable(v) for k, v in c.items()}
    return _wrap("controller", spec.config, sigma=float(cfg.sigma), budget=int(cfg.budget), confirm=int(cfg.confirm),
                 **groups, **settings)


def controller_label(cfg) -> str:
    """The controller's name in results: ``controller.label`` where set (``kmf_paper``), else ``controller.name``."""
    return str(cfg.controller.get("label") or cfg.controller.name)


def _changed_spec(spec: dict, scenario) -> dict:
    """The true robot of a ``link_change`` scenario: DH row ``scenario.link`` with ``a`` and ``d`` scaled."""
    factor = float(scenario.link_factor)
    if factor == 1.0:
        return spec
    if not factor > 0:
        _fail("scenario.link_factor", f"must be > 0, got {factor}")
    if "dh" not in spec:
        _fail("scenario.link_factor", f"changes a DH row; robot {spec.get('name')!r} has no 'dh' table")
    rows = [dict(r) for r in spec["dh"]]
    i = int(scenario.link)
    if not 1 <= i <= len(rows):
        _fail("scenario.link", f"must be between 1 and {len(rows)} (the DH rows), got {i}")
    for k in ("a", "d"):
        if k in rows[i - 1]:
            rows[i - 1][k] = float(rows[i - 1][k]) * factor
    return {**spec, "dh": rows}


def _progress_bar(total: int, enabled: bool):
    from tqdm.auto import tqdm

    return tqdm(total=total, unit="ep", desc="episodes", disable=not enabled, dynamic_ncols=True, mininterval=1.0)


@dataclasses.dataclass(frozen=True)
class CellInputs:
    """Everything one cell's episodes need: the plants, the tasks and the oracle assignment ``S (n, m)``.

    ``plant_after``: the robot after a mid-episode change (or ``None``);
    ``model``: the plant a model-based controller believes in (DLS only).
    """

    robot: object
    plant: object
    plant_after: object
    model: object
    tasks: object
    target_id: np.ndarray
    S: np.ndarray


def _cell_tasks(cfg, cell: Cell, robot, final_plant, key, start: int, count: int):
    """``(tasks, target_id)`` of episodes ``start .. start + count - 1`` of ``cell``."""
    home = np.asarray(robot.home, np.float32)
    if cell.task == "random":
        q = float(cfg.task.q_range)
        jr = np.asarray(final_plant.joint_range)
        lo, hi = np.maximum(home - q, jr[:, 0]), np.minimum(home + q, jr[:, 1])
        tasks = random_tasks(final_plant, jax.random.fold_in(key, 0), count, lo, hi, start_q=home,
                             min_dist=float(cfg.task.min_dist), candidates=int(cfg.task.candidates),
                             first_index=start)
        return tasks, start + np.arange(count)
    return stack_tasks(named_task(final_plant, cell.task, start_q=home), count), np.zeros(count, int)


def cell_inputs(cfg, p: Plan, cell: Cell, key, start: int = 0, count: int | None = None) -> CellInputs:
    """Build one cell's plants and the tasks of episodes ``start .. start + count - 1`` (default: all
    ``cfg.episodes``), as ``run`` does. Random target ``i`` comes from ``fold_in(fold_in(key, 0), i)``,
    so a range gives the same tasks as the whole cell would."""
    robot = p.robots[cell.arrangement]
    pcfg = dataclasses.replace(p.plant, n_enabled=cell.dof)
    plant = _wrap("plant", make_plant, robot, pcfg)
    plant_after = _wrap("plant", make_plant, p.after[cell.arrangement], pcfg) if p.after else None
    final_plant = plant if plant_after is None else plant_after  # targets: reachable by the robot at the end
    E = int(cfg.episodes) - int(start) if count is None else int(count)
    tasks, target_id = _cell_tasks(cfg, cell, robot, final_plant, key, int(start), E)
    model = None
    if build(p.controller).needs_model:
        model = _wrap("plant", make_plant, p.models[cell.arrangement], pcfg)
    return CellInputs(robot, plant, plant_after, model, tasks, target_id, oracle_assignment(robot, plant))


def _run_chunk(cfg, p: Plan, cell: Cell, c: CellInputs, key, chunk: Chunk):
    """Episodes ``chunk.start .. chunk.stop - 1`` of ``cell``: ``(episodes, steps or None, wall_s)``.

    ``c`` holds the tasks of ``size`` episodes from ``chunk.start`` (the chunk padded to the run's
    chunk size, so every chunk runs the one compiled program); the rows past ``chunk.stop`` are dropped.
    """
    robot, keep = c.robot, chunk.stop - chunk.start
    t0 = time.perf_counter()
    res = run_episodes(c.plant, c.tasks, p.controller, jax.random.fold_in(key, 1), S=c.S, engine=p.engine,
                       first_index=chunk.start, model=c.model, plant_after=c.plant_after)
    wall = time.perf_counter() - t0
    res = jax.tree_util.tree_map(lambda x: np.asarray(x)[:keep], res)
    res["wall_s"] = np.full(keep, wall / keep)
    meta = {"experiment": str(cfg.experiment), "scenario": str(cfg.scenario.name), "robot": robot.name,
            "controller": controller_label(cfg), "noise_pos": float(cfg.engine.noise_pos),
            "noise_rot": float(cfg.engine.noise_rot), "dropout_rate": float(cfg.engine.dropout_rate),
            "seed": int(cfg.seed), "cell": cell.index, "arrangement": cell.arrangement,
            "points": ",".join(cell.sites), "n_points": len(cell.sites), "dof": cell.dof, "task": cell.task,
            "sigma": float(cfg.sigma), "budget": int(cfg.budget)}
    ep = episodes_frame(res, meta, first_index=chunk.start)
    ep["target_id"] = c.target_id[:keep]
    tq = np.asarray(c.tasks.target_q)[:keep]
    for j in range(tq.shape[1]):
        ep[f"target_q{j}"] = tq[:, j]
    front = [k for k in EPISODE_COLUMNS if k in ep.columns]
    ep = ep[front + [k for k in ep.columns if k not in front]]
    steps = None
    if p.engine.trace:
        steps = steps_frame(res, first_index=chunk.start, point_names=list(cell.sites))
        steps.insert(0, "cell", cell.index)
    return ep, steps, wall


def _summary(cfg, ep: pd.DataFrame, cells_wall: list[float], p: Plan) -> dict:
    total = cell_stats(ep)
    wall = float(sum(cells_wall))
    cells = []
    for cell, w in zip(p.cells, cells_wall):
        g = ep[ep["cell"] == cell.index]
        cells.append({"cell": cell.index, "arrangement": cell.arrangement, "points": list(cell.sites),
                      "dof": cell.dof, "task": cell.task, "wall_s": w, **cell_stats(g)})
    out = {
        "experiment": str(cfg.experiment),
        "scenario": str(cfg.scenario.name),
        "robot": str(ep["robot"].iloc[0]),
        "controller": controller_label(cfg),
        "seed": int(cfg.seed),
        "sigma": float(cfg.sigma),
        "budget": int(cfg.budget),
        **total,
        "failure_reasons": {str(k): int(v) for k, v in ep["failure_reason"].value_counts().items() if v and k != "none"},
        "final_dist_max_median": float(ep["final_dist_max"].median()),
        "wall_s": wall,
        "episodes_per_s": len(ep) / wall if wall > 0 else float("nan"),
        "controller_steps_per_s": float(ep["steps"].sum()) / wall if wall > 0 else float("nan"),
        "backend": jax.default_backend(),
        "devices": jax.device_count(),
        "cells": cells,
    }
    return out


def _paragraph(s: dict) -> str:
    return (f"{s['experiment']}: {s['robot']}, controller {s['controller']}, {len(s['cells'])} cell(s), "
            f"{s['episodes']} episodes: success {s['successes']}/{s['episodes']} = {s['success_rate']:.3f} "
            f"[Wilson 95% {s['ci_low']:.3f}, {s['ci_high']:.3f}] within {s['budget']} steps at sigma {s['sigma']}; "
            f"steps median {s['steps_median']:.0f} (q25 {s['steps_q25']:.0f}, q75 {s['steps_q75']:.0f}, failures "
            f"counted at the budget); failures by reason {s['failure_reasons'] or {}}; "
            f"{s['wall_s']:.1f} s including compilation on {s['backend']} = {s['episodes_per_s']:.1f} episodes/s, "
            f"{s['controller_steps_per_s']:.0f} controller steps/s.")


def use_compilation_cache(path) -> str | None:
    """Keep JAX's compiled programs in ``path`` (``~`` expanded) unless a cache folder is already
    set (``JAX_COMPILATION_CACHE_DIR`` or ``jax_compilation_cache_dir``) or ``path`` is ``None``.

    Returns the folder in use. JAX fixes the folder at its first compilation in a process, so
    call this before anything is compiled (``run`` does).
    """
    current = jax.config.jax_compilation_cache_dir
    if current or path is None:
        return current or None
    folder = Path(str(path)).expanduser()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        log.warning("engine.compilation_cache=%s cannot be used (%s); compiling without a cache", path, e)
        return None
    jax.config.update("jax_compilation_cache_dir", str(folder))
    return str(folder)


def run(cfg, out_dir) -> dict:
    """Run the experiment ``cfg`` (a composed config) and write its results into ``out_dir``.

    Returns the summary (also written to ``summary.json``). Validation
    happens before anything is compiled or written. Episodes are computed and
    stored chunk by chunk (``engine.chunk_size``, see ``kmfjax.run_store``):
    run the same config into the same ``out_dir`` again after a crash and only
    the missing chunks are computed; a finished run is not run again. While it writes, the run
    holds ``out_dir/run.lock`` (``kmfjax.run_store.run_lock``): a second process started on the same
    ``out_dir`` is refused with a ``ConfigError`` naming the holder.
    """
    p = plan(cfg)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    try:
        with run_lock(out):
            return _run(cfg, p, out)
    except RunLocked as e:
        raise ConfigError(f"hydra.run.dir: {e}") from None


def _run(cfg, p: Plan, out: Path) -> dict:
    """``run``'s body, with the run directory's lock held."""
    resolved = OmegaConf.to_container(cfg, resolve=True)
    E = int(cfg.episodes)
    size = min(int(p.engine.chunk_size), E)  # the compiled chunk (run_episodes' own rule)
    try:
        store = RunStore(out, resolved, len(p.cells), E, size)
    except ValueError as e:
        raise ConfigError(f"hydra.run.dir: {e}") from None
    if store.complete:
        if is_complete(out):
            log.info("%s: already complete in %s (manifest.json); nothing to run", cfg.experiment, out)
            return json.loads((out / "summary.json").read_text())
        store.forget()
    (out / "config.yaml").write_text(OmegaConf.to_yaml(cfg, resolve=True))
    use_compilation_cache(cfg.engine.get("compilation_cache"))
    key = jax.random.key(int(cfg.seed))
    done = store.done_episodes
    log.info("%s: %d cell(s) x %d episodes in chunks of %d, controller %s, robot %s, plant %s, on %s -> %s%s",
             cfg.experiment, len(p.cells), E, size, cfg.controller.name, cfg.robot.name, p.plant.mode,
             jax.default_backend(), out, f" (resuming: {done} episodes already done)" if done else "")
    x64 = jax.enable_x64(True) if p.engine.dtype == "float64" else contextlib.nullcontext()
    with x64, _progress_bar(len(p.cells) * E, bool(cfg.progress)) as bar:
        bar.update(done)
        for cell in p.cells:
            pending = store.pending(cell.index)
            if not pending:
                continue
            bar.set_postfix_str(f"{cell.arrangement} dof={cell.dof} {cell.task}", refresh=False)
            c = None
            for chunk in pending:
                if c is None:  # the plants once per cell, random tasks per chunk (named ones are the same)
                    c = cell_inputs(cfg, p, cell, key, start=chunk.start, count=size)
                elif cell.task == "random":
                    final = c.plant if c.plant_after is None else c.plant_after
                    tasks, target_id = _cell_tasks(cfg, cell, c.robot, final, key, chunk.start, size)
                    c = dataclasses.replace(c, tasks=tasks, target_id=target_id)
                ep, st, wall = _run_chunk(cfg, p, cell, c, key, chunk)
                store.write(chunk, ep, st, wall)
                bar.update(chunk.stop - chunk.start)
                log.debug("cell %d episodes %d..%d: success %.3f in %.1f s", cell.index, chunk.start,
                          chunk.stop - 1, ep["success"].mean(), wall)
    ep = store.episodes()
    atomic_write(out / "episodes.parquet", lambda f: ep.to_parquet(f, index=False))
    if p.engine.trace:
        store.combine_steps(out / "steps.parquet")
    summary = _summary(cfg, ep, [store.cell_wall(cell.index) for cell in p.cells], p)
    computed = sum(r["attempt"] == store.attempt for r in store.records.values())
    summary["chunks"] = {"total": len(store.plan), "computed": computed, "from_earlier_attempts": len(store.plan) - computed}
    if cfg.paper is not None:
        table = paper_table(cfg.paper, ep)
        summary["paper_comparison"] = json.loads(table.to_json(orient="records"))
        log.info("%s beside the paper (steps: median over episodes, failures at the budget):\n%s", cfg.paper,
                 format_table(table))
        if cfg.paper == "table4":
            pts = points_table(ep)
            summary["points_comparison"] = json.loads(pts.to_json(orient="records"))
            if len(pts):
                log.info("more control points against fewer, seed by seed (diff: median of the paired step "
                         "differences, bootstrap 95%% interval; p: Wilcoxon signed-rank):\n%s", format_table(pts))
    atomic_write(out / "summary.json", lambda f: f.write_text(json.dumps(summary, indent=2)))
    store.finish()
    log.info("%s", _paragraph(summary))
    return summary
