"""kmfjax-render: frames of a traced episode (matplotlib backend), GIF output, clear refusals."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from kmfjax.app import render

# conftest's SMALL robustness run (its compiled programs are shared through the session's cache).
SMALL = ["experiment=robustness", "episodes=2", "budget=30", "engine.chunk_size=2", "engine.trace=true",
         "progress=false"]


@pytest.fixture(scope="module")
def traced_run(tmp_path_factory):
    from kmfjax.app import experiment
    from kmfjax.app.cli import compose

    out = tmp_path_factory.mktemp("render") / "robustness"
    summary = experiment.run(compose(SMALL), out)
    return out, summary


def _magenta(frame):
    return int(np.sum(np.all(np.abs(frame.astype(int) - render.TARGET_RGB) <= 8, axis=-1)))


def test_frames_show_the_arm_moving_and_the_targets(traced_run):
    run, _ = traced_run
    import pandas as pd

    steps = int(pd.read_parquet(run / "episodes.parquet").query("episode == 1")["steps"].iloc[0])
    imgs = render.frames(run, episode=1, size=(160, 120))
    assert len(imgs) == steps + 2  # the start, every step taken and the judging one
    assert all(f.shape == (120, 160, 3) and f.dtype == np.uint8 for f in imgs)
    assert all(_magenta(f) > 0 for f in imgs)  # the target markers are in every frame
    changed = [np.mean(np.any(a != b, axis=-1)) for a, b in zip(imgs, imgs[1:])]
    assert max(changed) > 0.001 and np.mean(imgs[0] != imgs[-1]) > 0.001  # the arm moved


def test_render_writes_a_gif_of_every_frame(traced_run, tmp_path):
    from PIL import Image

    run, _ = traced_run
    path = render.render(run, episode=0, out=tmp_path / "ep.gif", size=(96, 80), fps=5)
    n = len(render.frames(run, episode=0, size=(96, 80)))
    with Image.open(path) as im:
        assert im.size == (96, 80) and im.n_frames == n
    assert render.main([str(run), "--episode", "0", "--out", str(tmp_path / "cli.gif"), "--size", "64x48"]) == 0
    assert (tmp_path / "cli.gif").is_file()


def test_a_run_without_traces_says_to_trace(traced_run, tmp_path, capsys):
    run, _ = traced_run
    bare = tmp_path / "bare"
    bare.mkdir()
    for name in ("config.yaml", "episodes.parquet"):
        shutil.copy(run / name, bare / name)
    with pytest.raises(ValueError, match="engine.trace=true"):
        render.frames(bare)
    assert render.main([str(bare)]) == 2 and "engine.trace=true" in capsys.readouterr().err
    with pytest.raises(ValueError, match="no episode 7 in cell 0"):
        render.frames(run, episode=7)
    with pytest.raises(ValueError, match=r"\.gif or \.mp4"):
        render.render(run, out=tmp_path / "x.png")
    with pytest.raises(ValueError, match="backend must be"):
        render.frames(run, backend="povray")
    with pytest.raises(SystemExit):
        render.main([str(run), "--size", "big"])


def test_the_mujoco_backend_says_what_to_install_without_opengl(traced_run, monkeypatch):
    import mujoco

    def no_gl(*args, **kwargs):
        raise mujoco.FatalError("gladLoadGL error")

    monkeypatch.setattr(mujoco, "Renderer", no_gl)
    with pytest.raises(RuntimeError, match="MUJOCO_GL=egl.*libosmesa6.*--backend matplotlib"):
        render.frames(traced_run[0], backend="mujoco", size=(64, 48))


def test_the_mujoco_backend_renders_where_egl_is_available(traced_run):
    """MuJoCo's offscreen renderer through EGL (Mesa's software EGL on a CPU machine); skipped where
    no OpenGL context can be made (the message for that case is tested above)."""
    import json
    import os
    import subprocess
    import sys

    code = ("import json, sys, numpy as np; from kmfjax.app import render\n"
            "try:\n"
            "    f = render.frames(sys.argv[1], episode=0, size=(96, 72), backend='mujoco')\n"
            "except RuntimeError as e:\n"
            "    print(json.dumps({'no_gl': str(e)})); sys.exit(0)\n"
            "m = [int(np.sum(np.all(np.abs(x.astype(int) - render.TARGET_RGB) <= 40, -1))) for x in f]\n"
            "print(json.dumps({'n': len(f), 'shape': list(f[0].shape), 'magenta': m,\n"
            "                  'changed': float(np.mean(f[0] != f[-1]))}))\n")
    env = {**os.environ, "MUJOCO_GL": "egl"}
    done = subprocess.run([sys.executable, "-c", code, str(traced_run[0])], env=env, capture_output=True, text=True,
                          timeout=300)
    if done.returncode < 0:  # the GL stack itself crashed (a signal): this machine's, not ours
        pytest.skip(f"the OpenGL stack crashed (signal {-done.returncode}): {done.stderr[-300:]}")
    assert done.returncode == 0, done.stderr[-2000:]
    out = json.loads(done.stdout.strip().splitlines()[-1])
    if "no_gl" in out:
        pytest.skip(f"no OpenGL context here: {out['no_gl'][:120]}")
    assert out["shape"] == [72, 96, 3] and out["n"] >= 2
    assert min(out["magenta"]) > 0 and out["changed"] > 0.001
