"""A newcomer's first hour, through the real console scripts in subprocesses: a refused re-run that
leaves a finished run as it was, typos with a suggestion, one-line errors, our own help, a bare
``kmfjax``, smoke on every robot, one's own robot from a folder of one's own, and ``kmfjax-show``."""

from __future__ import annotations

import hashlib
import itertools
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import SMALL

from kmfjax.app import cli
from kmfjax.app.cli import compose
from kmfjax.app.plan import CHUNK_SIZES, default_chunk_size, plan
from kmfjax._config_paths import conf_dir
from kmfjax.sim.robots.registry import builtin_names
from kmfjax.app.schema import ConfigError

ROOT = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def _run(*args, cwd=None, timeout=600):
    exe = BIN / args[0]
    assert exe.is_file(), f"the {args[0]} console script is not installed"
    return subprocess.run([str(exe), *args[1:]], capture_output=True, text=True, timeout=timeout, cwd=cwd,
                          env=os.environ.copy())


def _digests(folder: Path) -> dict:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    """``kmfjax -m experiment=smoke <SMALL> sigma=0.02,0.03``: two finished runs in one sweep folder."""
    out = tmp_path_factory.mktemp("cli") / "sweep"
    done = _run("kmfjax", "-m", "experiment=smoke", *SMALL, "sigma=0.02,0.03", f"hydra.sweep.dir={out}")
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    return out


def test_a_refused_rerun_leaves_a_finished_run_byte_for_byte(sweep):
    run = sweep / "0"
    before = _digests(run)
    assert {".hydra/config.yaml", ".hydra/overrides.yaml", "summary.json", "kmfjax.log"} <= set(before)
    refused = _run("kmfjax", "experiment=smoke", *SMALL, "sigma=0.05", f"hydra.run.dir={run}")
    assert refused.returncode == 2
    assert "holds another run" in refused.stderr and "sigma: 0.02 -> 0.05" in refused.stderr, refused.stderr
    assert _digests(run) == before  # no new snapshot, no error.json, nothing appended to the log
    # The same config again: found finished, nothing run, nothing written either.
    again = _run("kmfjax", "experiment=smoke", *SMALL, "sigma=0.02", f"hydra.run.dir={run}")
    assert again.returncode == 0 and "already complete" in again.stdout, again.stderr[-2000:]
    assert _digests(run) == before


@pytest.mark.parametrize("override", ["controler.k=4", "+controler.k=4"])
def test_an_unknown_key_fails_with_or_without_plus_suggesting_the_key(tmp_path, override):
    done = _run("kmfjax", "experiment=smoke", override, f"hydra.run.dir={tmp_path / 'run'}")
    assert done.returncode == 2
    assert done.stderr.strip() == ("kmfjax: error: controler.k: unknown key; did you mean controller.k?  "
                                   "(--verbose: the traceback)"), done.stderr
    assert not (tmp_path / "run" / "manifest.json").exists()
    if not override.startswith("+"):  # refused before Hydra made the run directory
        assert not (tmp_path / "run").exists()


def test_the_schema_suggests_the_nearest_key_at_every_level():
    check = cli.check_overrides
    for bad, good in [("episdoes=3", "episodes"), ("engine.chunksize=4", "engine.chunk_size"),
                      ("controller.kk=4", "controller.k"), ("task.q_rnge=1", "task.q_range")]:
        with pytest.raises(ConfigError, match=rf"did you mean {re.escape(good)}\?"):
            check([bad])
    check(["controller.k=4", "tracker=noise_1mm", "hydra/launcher=joblib", "+x=1", "arrangements.mine=[a]"])


def test_a_config_error_is_one_line_and_verbose_shows_the_traceback(tmp_path):
    done = _run("kmfjax", "experiment=smoke", "controller.k=0", f"hydra.run.dir={tmp_path / 'a'}")
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("kmfjax: error: controller.k"), done.stderr
    verbose = _run("kmfjax", "--verbose", "experiment=smoke", "controller.k=0", f"hydra.run.dir={tmp_path / 'b'}")
    assert verbose.returncode != 0
    assert "Traceback" in verbose.stderr and "ConfigError: controller.k" in verbose.stderr


def _size(name: str) -> int:
    """Episodes of ``experiment=name``: cells x episodes x the jobs of its sweep grid."""
    cfg = compose([f"experiment={name}"], return_hydra=True)
    p = plan(compose([f"experiment={name}"]))
    grid = [str(v).split(",") for v in (cfg.hydra.sweeper.params or {}).values()]
    return len(p.cells) * p.episodes * len(list(itertools.product(*grid)))


def test_help_lists_every_experiment_with_its_size_the_keys_examples_and_results():
    done = _run("kmfjax", "--help")
    assert done.returncode == 0, done.stderr
    text = done.stdout
    listed = dict(re.findall(r"^  (\w+) +(\d+) episodes", text, flags=re.M))
    names = sorted(p.stem for p in (conf_dir() / "experiment").glob("*.yaml"))
    assert sorted(listed) == names
    for name in names:
        assert int(listed[name]) == _size(name), name
    for key in ("episodes=N", "seed=S", "sigma=X", "budget=N", "controller.k=N"):
        assert f"  {key}" in text, key
    examples = text.split("== Examples ==")[1].split("==")[0]
    assert len([ln for ln in examples.splitlines() if ln.strip().startswith("kmfjax ")]) == 5
    assert "outputs/EXPERIMENT/DATE_TIME" in text and "kmfjax-show" in text
    assert "Powered by Hydra" not in text and "Failed to import" not in text + done.stderr


def test_bare_kmfjax_prints_the_help_and_a_hint_and_runs_nothing(tmp_path):
    done = _run("kmfjax", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    assert "== Experiments (experiment=NAME) ==" in done.stdout and cli.BARE_HINT in done.stdout
    assert list(tmp_path.iterdir()) == []


#: ``experiment=smoke`` measured at seed 0 on the CPU (README, "Experiments"): successes of 8 per robot.
SMOKE_SUCCESSES = {"continuum9": 8, "continuum9_continuous": 8, "arm3": 8, "planar2": 8, "panda7": 8, "arm12": 7,
                   "snake": 5}


@pytest.mark.parametrize("robot", builtin_names())
def test_smoke_plans_on_every_builtin_robot_with_its_own_sites(robot):
    assert robot in SMOKE_SUCCESSES  # a new robot gets its measured smoke result in the README too
    cfg = compose(["experiment=smoke", f"robot={robot}"])
    p = plan(cfg)
    assert [c.sites for c in p.cells] == [tuple(p.robots["robot"].sites)]


@pytest.mark.slow
@pytest.mark.parametrize("robot", builtin_names())
def test_smoke_runs_on_every_builtin_robot_as_the_readme_says(tmp_path, robot):
    done = _run("kmfjax", "experiment=smoke", f"robot={robot}", "progress=false", f"hydra.run.dir={tmp_path}")
    assert done.returncode == 0, done.stderr[-2000:]
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["episodes"] == 8 and s["successes"] == SMOKE_SUCCESSES[robot], s["successes"]


def test_an_arrangement_made_for_another_robot_suggests_robot_sites():
    with pytest.raises(ConfigError, match=r"arrangements.three: robot 'arm3' has no site named 'link6_end'.*"
                                          r"arrangement=robot_sites"):
        plan(compose(["experiment=robustness", "robot=arm3"]))
    assert plan(compose(["experiment=robustness", "robot=arm3", "arrangement=robot_sites"])).cells


def test_cpu_runs_default_to_small_chunks():
    assert default_chunk_size("cpu") == CHUNK_SIZES["cpu"] == 64 and default_chunk_size("gpu") == 256
    assert plan(compose(["experiment=robustness"])).engine.chunk_size == default_chunk_size()
    assert plan(compose(["experiment=robustness", "engine.chunk_size=128"])).engine.chunk_size == 128


def _readme_block(title: str) -> str:
    section = (ROOT / "README.md").read_text().split(f"## {title}\n")[1].split("\n## ")[0]
    return re.search(r"```bash\n(.*?)```", section, flags=re.S).group(1)


def test_the_readme_own_robot_example_runs_from_a_temporary_folder(tmp_path):
    (tmp_path / ".venv").symlink_to(BIN.parent, target_is_directory=True)
    done = subprocess.run(["bash", "-euo", "pipefail", "-c", _readme_block("Your own robot")], cwd=tmp_path,
                          capture_output=True, text=True, timeout=900, env=os.environ.copy())
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    [summary] = (tmp_path / "outputs" / "smoke").glob("*/summary.json")
    s = json.loads(summary.read_text())
    assert s["robot"] == "myarm" and s["cells"][0]["points"] == ["link2_end", "link4_end"] and s["episodes"] == 8


def test_an_mjcf_robot_in_a_folder_of_ones_own_plans_with_its_sites(tmp_path, monkeypatch):
    """The README's MJCF variant: ``mjcf:`` a path relative to where kmfjax runs, ``sites:`` the file's sites."""
    from kmfjax.sim.robots.dh import mjcf_from_dh, parse_table

    rows = parse_table([{"d": 0.1, "a": 0.0, "alpha": "pi/2"}, {"a": 0.25, "alpha": 0}, {"a": 0.2, "alpha": 0}])
    (tmp_path / "myarm.xml").write_text(mjcf_from_dh(rows, name="myarm"))
    (tmp_path / "myconf" / "robot").mkdir(parents=True)
    (tmp_path / "myconf" / "robot" / "myarm.yaml").write_text(
        "name: myarm\nmjcf: myarm.xml\nsites: [link1_end, link3_end]\n")
    monkeypatch.chdir(tmp_path)
    p = plan(compose(["experiment=smoke", "robot=myarm", f"hydra.searchpath=[file://{tmp_path / 'myconf'}]"]))
    assert p.robot_name == "myarm" and p.cells[0].sites == ("link1_end", "link3_end") and p.cells[0].dof == 3


def test_kmfjax_show_prints_a_run_and_a_sweep_and_writes_figures(sweep, tmp_path):
    s0 = json.loads((sweep / "0" / "summary.json").read_text())
    one = _run("kmfjax-show", str(sweep / "0"))
    assert one.returncode == 0, one.stderr
    assert f"{s0['successes']}/{s0['episodes']} = {s0['success_rate']:.3f}" in one.stdout
    assert "CI95" in one.stdout and "Times:" in one.stdout
    both = _run("kmfjax-show", str(sweep), "--figures", str(tmp_path / "fig"))
    assert both.returncode == 0, both.stderr
    table = both.stdout.split("Success and steps by sigma")[1]
    assert re.search(r"^ +0\.02 ", table, flags=re.M) and re.search(r"^ +0\.03 ", table, flags=re.M), both.stdout
    for name in ("success.png", "steps.png", "final_dist.png", "distance.png"):  # SMALL runs are traced
        assert (tmp_path / "fig" / name).read_bytes()[:4] == b"\x89PNG", name
    empty = _run("kmfjax-show", str(tmp_path / "nothing"))
    assert empty.returncode == 2 and "no episodes.parquet" in empty.stderr


def test_the_run_log_holds_its_records_until_the_run_starts(tmp_path):
    import logging

    from kmfjax.app.run_log import RunFileHandler

    h = RunFileHandler(tmp_path / "run.log")
    rec = logging.LogRecord("kmfjax", logging.INFO, __file__, 1, "held", None, None)
    h.handle(rec)  # Handler.handle takes and releases the handler's lock: not the file's start
    assert not (tmp_path / "run.log").exists()
    h.start()
    h.handle(logging.LogRecord("kmfjax", logging.INFO, __file__, 2, "straight", None, None))
    h.close()
    assert (tmp_path / "run.log").read_text() == "held\nstraight\n"
