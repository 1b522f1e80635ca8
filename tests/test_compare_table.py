"""kmfjax.analysis.compare: the side-by-side table splits rows by a swept target range (experiment=far)."""

from __future__ import annotations

import pandas as pd

from kmfjax.analysis.compare import comparison_table, wide_table


def _episodes(q_ranges):
    rows = []
    for q in q_ranges:
        for c, ok in (("kmf", 3), ("broyden", 2)):
            for e in range(4):
                rows.append({"scenario": "nominal", "robot": "continuum9", "controller": c, "task.q_range": q,
                             "success": e < ok, "steps": 10 + e, "final_dist_max": 0.01, "budget": 300})
    return pd.DataFrame(rows)


def test_rows_split_by_a_swept_q_range_only_where_it_varies():
    long = comparison_table(_episodes([0.9, 1.2]))
    assert list(long["task.q_range"]) == [0.9, 0.9, 1.2, 1.2] and list(long["controller"]) == ["kmf", "broyden"] * 2
    assert list(long["success"]) == [0.75, 0.5, 0.75, 0.5]
    wide = wide_table(long)
    assert list(wide["task.q_range"]) == [0.9, 1.2] and (wide["episodes"] == 4).all()
    one = comparison_table(_episodes([0.9]))
    assert "task.q_range" not in one.columns and len(one) == 2
