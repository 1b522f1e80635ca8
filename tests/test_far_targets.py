"""Far targets: Table 4's task 3 (the back-arch) is solved with 3 control points at a small size.

The arm is the paper's (continuous joints, ``experiment=table4``'s robot); with continuum9's
[-pi, pi] limits every local controller stalls there at a joint limit (docs/far-targets.md), so
this test is what shows a regression of far-target reaching in CI.
"""

from __future__ import annotations


from kmfjax.app import experiment
from kmfjax.app.cli import compose


def test_table4_task3_three_points_reaches(tmp_path):
    cfg = compose(["experiment=table4", "task=table4_task3", "arrangement=three", "episodes=8",
                   "engine.chunk_size=8", "progress=false"])
    assert cfg.budget == 300 and cfg.robot.name == "continuum9_continuous"
    summary = experiment.run(cfg, tmp_path / "far")
    assert summary["episodes"] == 8
    # Measured (seed 0): 8 of 8 reach; the paper's run took 92 steps.
    assert summary["successes"] >= 6, summary
    assert summary["steps_median"] <= 150, summary
