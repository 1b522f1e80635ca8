"""kmfjax._compat: the private JAX and Hydra APIs kmfjax relies on still answer as it expects."""

from __future__ import annotations

import subprocess
import sys

from kmfjax._compat import hydra_command_overrides, jax_backends_started, split_sweep_arguments


def test_backends_started_before_and_after_jax_starts():
    code = ("from kmfjax._compat import jax_backends_started as s; a = s(); import jax; jax.devices(); "
            "print(a, s())")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out[-2:] == ["False", "True"]
    assert isinstance(jax_backends_started(), bool)


def test_split_sweep_arguments_gives_hydras_jobs():
    from hydra.core.override_parser.overrides_parser import OverridesParser

    parsed = OverridesParser.create().parse_overrides(["controller.k=8,12", "seed=0,1", "sigma=0.03"])
    jobs = split_sweep_arguments(parsed)
    assert len(jobs) == 4 and all("sigma=0.03" in j for j in jobs)
    assert {tuple(sorted(j)) for j in jobs} == {tuple(sorted([f"controller.k={k}", f"seed={s}", "sigma=0.03"]))
                                               for k in (8, 12) for s in (0, 1)}


def test_hydra_command_overrides_leaves_out_the_flags():
    argv = ["-m", "--cfg", "job", "--resolve", "experiment=smoke", "controller.k=8,12", "+x=1", "hydra.run.dir=a"]
    assert hydra_command_overrides(argv) == ["experiment=smoke", "controller.k=8,12", "+x=1", "hydra.run.dir=a"]
