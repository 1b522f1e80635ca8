"""Every notebook executes end to end at a small size (nbclient), on runs the fixtures wrote."""

from __future__ import annotations

from pathlib import Path

import jupytext
import nbformat
import pytest
from conftest import COMPARE, NOISE, SWEEP
from nbclient import NotebookClient

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
NAMES = sorted(p.stem for p in NOTEBOOKS.glob("*.py"))


def test_the_notebooks_exist():
    assert NAMES == ["01_reproduce_paper", "02_sweeps", "03_robot_gallery", "04_baselines", "05_diagnostics"]


def _with_parameters(nb, params: dict):
    """Insert a cell after the one tagged ``parameters`` (papermill's convention)."""
    idx = [i for i, c in enumerate(nb.cells) if "parameters" in c.get("metadata", {}).get("tags", [])]
    assert len(idx) == 1, "each notebook has exactly one cell tagged 'parameters'"
    src = "\n".join(f"{k} = {v!r}" for k, v in params.items())
    nb.cells.insert(idx[0] + 1, nbformat.v4.new_code_cell(src))
    return nb


@pytest.mark.parametrize("name", NAMES)
def test_notebook_executes(name, runs_root, paper_runs, sweep_run, compare_run, noise_run, tmp_path):
    nb = jupytext.read(NOTEBOOKS / f"{name}.py")
    assert all(not c.get("outputs") for c in nb.cells if c.cell_type == "code")
    params = {"DATA": str(runs_root), "EPISODES": 2}
    if name == "02_sweeps":
        params["SWEEP"] = SWEEP
    if name == "04_baselines":
        params["SWEEP"] = COMPARE
        params["NOISE_SWEEP"] = NOISE
    if name == "05_diagnostics":
        params["RUN"] = "robustness"  # the fixtures' traced robustness run (tests/conftest.py SMALL)
    nb = _with_parameters(nb, params)
    before = {p: p.stat().st_mtime_ns for p in runs_root.rglob("*.parquet")}
    NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    images = sum(1 for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])
                 if "image/png" in o.get("data", {}))
    assert images >= 1, "the notebook drew no figure"
    # The runs the fixtures wrote are read, not run again.
    assert {p: p.stat().st_mtime_ns for p in runs_root.rglob("*.parquet")} == before
