"""The ``kmfjax`` command: Hydra's ``@hydra.main`` over ``conf/config.yaml``.

    kmfjax experiment=robustness episodes=1000
    kmfjax -m experiment=robustness controller.k=8,12 sigma=0.02,0.03

``experiments/run.py`` is the same entry point as a script.
"""

from __future__ import annotations

import datetime
import logging
import os
import re
import subprocess
import sys
import traceback
import warnings
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from hydra.errors import HydraException
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from kmfjax.app import experiment
from kmfjax.app import gpu_slots
from kmfjax.app.store import run_log
from kmfjax.app.store import strict_json
from kmfjax.app.config import schema
from kmfjax._compat import filter_config_groups, hydra_command_overrides
from kmfjax.app.store.job_status import ERROR_FILE
from kmfjax._config_paths import conf_search_path
from kmfjax.app.store.run_store import LOCK, MANIFEST, atomic_write, is_complete
from kmfjax.app.config.schema import ConfigError

log = logging.getLogger("kmfjax")

# conf/hydra/launcher/joblib.yaml shares its name with the plugin's structured config, so Hydra
# checks it against that schema (typos in hydra.launcher.* fail) and says the matching is deprecated.
_SCHEMA_MATCHING = r"\s*'hydra/launcher/joblib' is validated against ConfigStore schema"
warnings.filterwarnings("ignore", message=_SCHEMA_MATCHING, category=UserWarning)

# `${kmfjax.jobs_at_once:N}`: one job per GPU of this machine (N without GPUs); the joblib launcher's n_jobs.
OmegaConf.register_new_resolver("kmfjax.jobs_at_once", gpu_slots.jobs_at_once, replace=True)

__all__ = ["app", "main", "compose", "ensure_run", "check_overrides"]


def compose(overrides=(), return_hydra: bool = False) -> DictConfig:
    """The composed run config for command-line style ``overrides`` (for Python and Jupyter).

    ``compose(["experiment=table2", "episodes=4"])`` is what ``kmfjax
    experiment=table2 episodes=4`` would run (without Hydra's run directory;
    ``return_hydra=True`` adds the ``hydra`` node, e.g. a sweep's parameters).
    """
    from hydra import compose as _compose
    from hydra import initialize_config_dir, initialize_config_module

    schema.register()
    where = conf_search_path()
    if where.startswith("pkg://"):
        init = initialize_config_module(config_module=where[len("pkg://"):], version_base="1.3")
    else:
        init = initialize_config_dir(config_dir=where, version_base="1.3")
    with init, warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=_SCHEMA_MATCHING, category=UserWarning)
        return _compose(config_name="config", overrides=list(overrides), return_hydra_config=return_hydra)


def ensure_run(run_dir, overrides=(), multirun: bool = False) -> Path:
    """Run ``kmfjax <overrides>`` into ``run_dir`` unless a finished run is already there.

    A run is finished when it is complete (``kmfjax.app.store.run_store.is_complete``: ``summary.json`` and
    ``episodes.parquet``; a multirun when every job directory under ``run_dir`` is). Runs in a subprocess with this
    Python, so a notebook kernel stays small. Returns ``Path(run_dir)``.
    """
    run_dir = Path(run_dir)
    if multirun:
        jobs = [p.parent for p in run_dir.glob("*/.hydra")]
        if jobs and all(is_complete(j) for j in jobs):
            return run_dir
        where = f"hydra.sweep.dir={run_dir}"
    else:
        if is_complete(run_dir):
            return run_dir
        where = f"hydra.run.dir={run_dir}"
    cmd = [sys.executable, "-m", "kmfjax.app.cli", *(["-m"] if multirun else []), *overrides, where]
    subprocess.run(cmd, check=True)
    return run_dir


def _pin_gpus(hc) -> None:
    """Under the joblib launcher, give this worker process GPUs of its own (``kmfjax.app.gpu_slots``)."""
    if not str(hc.launcher.get("_target_", "")).endswith("JoblibLauncher"):
        return
    try:
        per_job = gpu_slots.gpus_per_job()
    except ValueError as e:
        raise ConfigError(str(e)) from None
    from kmfjax._compat import jax_backends_started

    before = os.environ.get("CUDA_VISIBLE_DEVICES")
    mine = gpu_slots.pin(per_job)
    if mine is None:
        return
    if jax_backends_started() and before != os.environ.get("CUDA_VISIBLE_DEVICES"):
        log.warning("JAX started before the job could pin its GPUs; it sees CUDA_VISIBLE_DEVICES=%s", before)
    log.info("job %s: GPU(s) %s of this machine (CUDA_VISIBLE_DEVICES)", hc.job.get("num"), ",".join(mine))


def _record_failure(out: Path, e: Exception, quiet: bool = False) -> None:
    """Leave ``error.json`` in the job's run directory (``kmfjax.app.store.job_status`` reports the job as failed)."""
    body = {"type": type(e).__name__, "message": str(e), "traceback": traceback.format_exc(),
            "time": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")}
    try:
        out.mkdir(parents=True, exist_ok=True)
        atomic_write(out / ERROR_FILE, lambda f: f.write_text(strict_json.dumps(body, indent=1)))
    except OSError as err:
        log.warning("could not write %s: %s", out / ERROR_FILE, err)
    if not quiet:
        log.error("failed: %s: %s (%s)", body["type"], body["message"], out / ERROR_FILE)


class _Refused(BaseException):
    """A ``ConfigError`` of a job run in this process, on its way to ``main`` past Hydra's job runner (which would
    print an "Error executing job" line before it)."""


def _holds_a_run(out: Path) -> bool:
    """Whether ``out`` holds a run (finished, partial or being written) that a new command must not touch."""
    return (out / MANIFEST).exists() or (out / LOCK).exists() or is_complete(out)


def _save_snapshot(out: Path, cfg: DictConfig) -> None:
    """Hydra's snapshot of the job in ``out/.hydra`` (what Hydra writes itself with ``hydra.output_subdir``
    set): ``config.yaml``, ``hydra.yaml``, ``overrides.yaml``."""
    hydra_cfg = HydraConfig.instance().cfg
    snap = out / ".hydra"
    snap.mkdir(parents=True, exist_ok=True)
    for name, node in (("config.yaml", cfg), ("hydra.yaml", hydra_cfg), ("overrides.yaml", hydra_cfg.hydra.overrides.task)):
        atomic_write(snap / name, lambda f, node=node: f.write_text(OmegaConf.to_yaml(node)))


def app(cfg: DictConfig) -> dict:
    """Run one composed config into Hydra's run (or sweep job) directory.

    Under the joblib launcher the job first claims its GPU(s) (``kmfjax.app.gpu_slots``). A directory that
    already holds a run (``manifest.json``, ``run.lock`` or a finished run) is touched only once the run
    store has accepted this config there (the same run, to resume or to find finished): until then the
    job writes nothing into it (Hydra's ``.hydra/`` snapshot and the log file wait, ``kmfjax.app.store.run_log``),
    so a refused command leaves it byte for byte as it was. A single run refused before it started (a
    ``ConfigError`` of the plan: a wrong value, a key added with ``+``) leaves nothing at all: no snapshot, no
    ``error.json``, not even the folders Hydra made for it (``kmfjax.app.store.run_log.RunDirWatch``). A job that
    raises otherwise in a directory of its own (a sweep's job from its start; a single run once it started, or
    crashing before) leaves ``error.json`` (type, message, traceback) there and re-raises, so Hydra reports it
    too; running the job again removes the file when it starts (while it runs, ``kmfjax.jobs`` lists it as
    unfinished).
    """
    hc = HydraConfig.get()
    out = Path(hc.runtime.output_dir)
    started = False
    fresh = not _holds_a_run(out)

    def start():
        nonlocal started
        started = True
        (out / ERROR_FILE).unlink(missing_ok=True)
        _save_snapshot(out, cfg)
        run_log.release()

    if fresh and hc.mode != RunMode.RUN:
        start()  # a sweep job's directory is the job's own from the start: any failure leaves error.json there
    try:
        _pin_gpus(hc)
        summary = experiment.run(cfg, out, on_start=None if started else start)
    except Exception as e:
        # A config error of a single run is printed once, by main; in a sweep the launcher runs the other jobs
        # on (Hydra raises the first failure once all have run), and errors are logged here too.
        to_main = isinstance(e, ConfigError) and hc.mode == RunMode.RUN
        if fresh and not started and not to_main:
            start()  # a crash before the run started (not a refusal) is still the job's failure: error.json
        if started:
            _record_failure(out, e, quiet=to_main)
        if to_main:
            if not started:  # refused before it started (the plan, the run store): no trace of this command
                run_log.remove_made_dirs(out)
            raise _Refused(e) from None
        raise
    return summary


#: The hint a bare ``kmfjax`` prints under the help.
BARE_HINT = "kmfjax: no experiment given, nothing run. Try: kmfjax experiment=smoke (a check of 35 s on a CPU)"


def _config_groups() -> set[str]:
    """The top-level config groups of the package's configs (``robot``, ``tracker``, ...)."""
    from kmfjax._config_paths import conf_dir

    return {p.name for p in conf_dir().iterdir() if p.is_dir() and p.name not in ("hydra", "__pycache__")}


def _controller_keys(spec) -> list[str]:
    """The keys of a registered controller's node (``kmfjax.app.config.schema.controller_schema``)."""
    import dataclasses

    return [f.name for f in dataclasses.fields(schema.controller_schema(spec))]


def controller_key_problem(key: str, controller: str, keys) -> str:
    """The one-line error for ``controller.<x>``, a key that ``controller`` (with node keys ``keys``) does not have:
    the nearest of its keys, else its keys, and which other controllers have ``x``."""
    import difflib

    from kmfjax.control import registry

    part = key.split(".")[1]
    keys = sorted(keys)
    close = difflib.get_close_matches(part, keys, n=1, cutoff=0.6)
    others = [n for n in registry.names() if part in _controller_keys(registry.get(n))]
    hint = f"did you mean controller.{close[0]}?" if close else f"its keys are {keys}"
    where = f" ({part} is a key of {', '.join(others)})" if others else ""
    return f"{key}: unknown key for controller {controller}{where}; {hint}"


def _chosen_controller(parsed):
    """``(option, keys)`` of the controller a command line chooses (``controller=broyden``: one option of the
    package's ``conf/controller``, not a sweep), or ``None`` (the experiment's or the default controller, a
    sweep over controllers, a controller of one's own: Hydra's composition checks those keys)."""
    from hydra.core.override_parser.types import OverrideType

    from kmfjax._config_paths import conf_dir
    from kmfjax.control import registry

    for o in parsed:
        if o.key_or_group != "controller" or o.type is not OverrideType.CHANGE or o.package or o.is_sweep_override():
            continue
        option = o.value()
        path = conf_dir() / "controller" / f"{option}.yaml"
        if not isinstance(option, str) or not path.is_file():
            return None
        import yaml

        name = (yaml.safe_load(path.read_text()) or {}).get("name", option)
        try:
            return option, _controller_keys(registry.get(str(name)))
        except KeyError:
            return None
    return None


def check_overrides(overrides) -> None:
    """Refuse a command-line override of a key that no schema knows, given without ``+`` (``controler.k=4``),
    with the closest known key (``kmfjax.app.config.schema.unknown_key``), before Hydra composes anything; Hydra's own
    message would only suggest ``+controler.k=4``, a key nobody reads. Where the command line chooses the
    controller (``controller=broyden``), a ``controller.*`` key is checked against that controller's own keys
    (``controller.k`` is KMF's, not Broyden's). Keys added with ``+`` are checked by the plan
    (``kmfjax.app.config.plan``). Raises ``ConfigError``."""
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.core.override_parser.types import OverrideType
    from hydra.errors import OverrideParseException

    try:
        parsed = OverridesParser.create().parse_overrides(list(overrides))
    except OverrideParseException:
        return  # Hydra's own message says what is wrong with the syntax
    own_groups = any(o.key_or_group == "hydra.searchpath" for o in parsed)
    groups = None
    chosen = _chosen_controller(parsed)
    for o in parsed:
        key = o.key_or_group
        if o.type is not OverrideType.CHANGE or o.package or key == "hydra" or key.startswith(("hydra.", "hydra/")):
            continue
        if "/" in key or ("." not in key and own_groups):
            continue  # a nested group (or one from a folder of one's own): Hydra knows its options
        if key.startswith("controller.") and chosen is not None:  # the chosen controller's own keys
            if key.split(".")[1] not in chosen[1]:
                raise ConfigError(controller_key_problem(key, chosen[0], chosen[1]))
            continue
        groups = _config_groups() if groups is None else groups
        problem = schema.unknown_key(key, extra=groups)
        if problem:
            raise ConfigError(f"{key}: {problem}")


def _missing_option(e) -> str | None:
    """Hydra's "Could not find 'robot/nosuch'" (13 lines with the search path) as one line: the group's options
    and the nearest one."""
    import difflib

    missing = str(getattr(e, "missing_cfg_file", None) or "")
    if "/" not in missing or e.options is None:
        return None
    group, option = missing.rsplit("/", 1)
    options = [o for o in e.options if not (group == "controller" and o.endswith("_schema"))]  # the schemas' nodes
    close = difflib.get_close_matches(option, options, n=1, cutoff=0.6)
    found = re.match(r"In '([^']+)':", str(e))
    where = f" (asked for in {found.group(1)})" if found and found.group(1) not in ("config", "hydra/config") else ""
    hint = f"did you mean {group}={close[0]}? " if close else ""
    return f"{group}={option}: no such option of {group}{where}; {hint}the options are {', '.join(options)}"


def _unknown_override(e) -> str | None:
    """Hydra's "Could not override 'controller.k'. To append to your config use +controller.k=8" (and OmegaConf's
    lines after it) as one line: the key of another controller, or the nearest key of its node."""
    import dataclasses
    import difflib

    from omegaconf.errors import ConfigAttributeError, ConfigKeyError

    cause = e.__cause__
    found = re.match(r"Could not override '([^']+)'", str(e))
    if not found or not isinstance(cause, (ConfigAttributeError, ConfigKeyError)):
        return None
    key, node = found.group(1), getattr(cause, "object_type", None)
    if not dataclasses.is_dataclass(node):
        return None
    keys = [f.name for f in dataclasses.fields(node)]
    if key.startswith("controller.") and "name" in keys:
        parent = getattr(cause, "parent_node", None)  # the composed node: its name is set (the schema's may not be)
        name = parent.get("name") if isinstance(parent, DictConfig) else None
        return controller_key_problem(key, name if name not in (None, "???") else node.__name__, keys)
    parent, part = key.rsplit(".", 1) if "." in key else ("", key)
    close = difflib.get_close_matches(part, keys, n=1, cutoff=0.6)
    hint = (f"did you mean {parent + '.' if parent else ''}{close[0]}?" if close
            else f"the keys of {parent or 'the config'} are {sorted(keys)}")
    return f"{key}: unknown key; {hint}"


def _print_error(e: BaseException) -> None:
    one_line = (_missing_option(e) or _unknown_override(e)) if isinstance(e, HydraException) else None
    if one_line:
        print(f"kmfjax: error: {one_line}  (--verbose: the traceback)", file=sys.stderr)
        return
    msg = str(e).strip()
    cause = e.__cause__
    if cause is not None and type(cause).__module__.startswith("omegaconf") and str(cause).strip() not in msg:
        msg += "\n" + str(cause).strip()
    print(f"kmfjax: error: {msg}  (--verbose: the traceback)", file=sys.stderr)


def main(argv=None) -> None:
    """Console script: the configs are the package's (``kmfjax._config_paths.conf_search_path``: the
    installed ``kmfjax/conf``, the checkout's ``conf/``, or ``$KMFJAX_CONF_DIR``); add folders of one's own
    with ``hydra.searchpath=[file:///path]`` or ``--config-dir /path``.

    Without arguments it prints the help (``conf/hydra/help/kmfjax.yaml``) and a hint, and runs nothing. A
    config error (an unknown key, a wrong value: ``ConfigError``, Hydra's composition errors) is printed
    as one message and exits with status 2; ``--verbose`` (or ``HYDRA_FULL_ERROR=1``) shows the traceback.
    """
    args = sys.argv[1:] if argv is None else list(argv)
    verbose = "--verbose" in args
    args = [a for a in args if a != "--verbose"]
    schema.register()
    filter_config_groups(schema.hide_schemas)  # the controllers' *_schema entries are not controllers
    run = hydra.main(version_base="1.3", config_path=conf_search_path(), config_name="config")(app)
    bare = not args
    argv0, sys.argv = sys.argv, [sys.argv[0] if sys.argv else "kmfjax", *(["--help"] if bare else args)]
    full = os.environ.get("HYDRA_FULL_ERROR")
    try:
        if not bare:
            overrides = hydra_command_overrides(args)
            check_overrides(overrides)
            if not {"-m", "--multirun"} & set(args):  # a single run: note which folders Hydra is to make
                # beside the other overrides (Hydra's parser takes them as one run of positional arguments)
                at = sys.argv.index(overrides[0], 1) if overrides else len(sys.argv)
                sys.argv.insert(at, f"++hydra.callbacks.kmfjax_run_dir._target_={run_log.__name__}.RunDirWatch")
        os.environ["HYDRA_FULL_ERROR"] = "1"  # errors reach this function, which prints them
        try:
            run()
        except SystemExit:  # Hydra ends --help with sys.exit(0)
            if bare:
                print(BARE_HINT)
            raise
    except (_Refused, ConfigError, HydraException, OmegaConfBaseException) as caught:
        e = caught.args[0] if isinstance(caught, _Refused) else caught
        if verbose or full not in (None, "", "0"):
            raise e from (None if e is not caught else e.__cause__)
        _print_error(e)
        raise SystemExit(2) from None
    finally:
        sys.argv = argv0
        if full is None:
            os.environ.pop("HYDRA_FULL_ERROR", None)
        else:
            os.environ["HYDRA_FULL_ERROR"] = full


if __name__ == "__main__":
    # Through the module's own name, so that launchers that pickle the task function (joblib,
    # submitit) refer to kmfjax.app.cli.app instead of copying this __main__'s.
    from kmfjax.app.cli import main as _main

    _main()
