"""MJX's notices about the optional Warp backend are dropped at import, and nothing else is."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from kmfjax.sim._mjx import NOTICES, quiet_import


def test_only_the_warp_notices_are_dropped(tmp_path, monkeypatch, capsys):
    (tmp_path / "noisy_module_for_test.py").write_text(
        "print('Failed to import warp: No module named warp')\n"
        "print('keep me: a message of its own')\n"
        "print('Failed to import mujoco_warp: No module named warp')\n"
        "VALUE = 3\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    mod = quiet_import("noisy_module_for_test")
    assert mod.VALUE == 3
    out = capsys.readouterr().out
    assert out == "keep me: a message of its own\n"
    assert quiet_import("noisy_module_for_test") is mod  # imported once
    assert all(n.startswith("Failed to import") for n in NOTICES)


def test_the_cli_and_the_package_print_no_warp_notice():
    kmfjax_cli = Path(sys.executable).with_name("kmfjax")
    for cmd in ([sys.executable, "-c", "import kmfjax.sim.plant, kmfjax.control.baselines"], [str(kmfjax_cli), "--help"]):
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr[-2000:]
        assert "Failed to import" not in done.stdout + done.stderr, (cmd, done.stdout[:500])
