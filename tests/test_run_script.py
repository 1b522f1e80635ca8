"""``python experiments/run.py`` is the ``kmfjax`` command itself (``kmfjax.app.cli.main``): the same override
check with the nearest key and one-line error, and the same help when given nothing."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _script(*args, cwd):
    return subprocess.run([sys.executable, str(ROOT / "experiments" / "run.py"), *args], capture_output=True, text=True,
                          timeout=300, cwd=cwd, env=os.environ.copy())


def test_an_unknown_key_is_refused_in_one_line_before_anything_is_written(tmp_path):
    done = _script("experiment=smoke", "controler.k=4", f"hydra.run.dir={tmp_path / 'run'}", cwd=tmp_path)
    assert done.returncode == 2
    assert done.stderr.strip() == ("kmfjax: error: controler.k: unknown key; did you mean controller.k?  "
                                   "(--verbose: the traceback)"), done.stderr
    assert not (tmp_path / "run").exists()


def test_no_arguments_print_the_help_and_run_nothing(tmp_path):
    done = _script(cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "nothing run" in done.stdout and "experiment=" in done.stdout
    assert not any(tmp_path.iterdir())
