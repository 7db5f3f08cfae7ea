"""Chapter 9.5's claim figures (``plots.shares_figure``, ``plots.svo_figure``) on a small synthetic ``tables.json``."""

from __future__ import annotations

import json

import matplotlib
import numpy as np
import pytest

from dpclite.evaluation import plots, tables

matplotlib.use("Agg")


def _doc() -> dict:
    """Both tables, one test sequence; fused row i of ``tables.CORRECTED`` has (1 + i) / 10 of the S-VO's error."""
    def table(distorted: bool) -> dict:
        svo = {"m_ate_trans_m": 1.0, "m_ate_rot_deg": 1.0, "seg_trans_pct": 4.0 if distorted else 2.0,
               "seg_rot_millideg_per_m": 10.0}
        rows = {"svo": svo}
        if distorted:
            rows["svo-undistorted"] = dict(svo, seg_trans_pct=2.0)
        for i, n in enumerate(tables.CORRECTED):
            for fuse in ("posegraph", "none"):
                rows[f"{n}/{fuse}"] = {k: v * (1 + i) / 10 for k, v in svo.items()}
        return {"title": "Table X (this run)", "caption": "", "experiment": "distorted" if distorted else "plain",
                "kitti": False, "seg_step": 10, "sequences": {"05": {"label": "05", "length_m": 850.0, "rows": rows}}}

    return json.loads(tables.tables_json({"table1": table(False), "table2": table(True)}))


def test_shares_figure_draws_two_bars_per_row_the_papers_means_and_the_thresholds():
    doc = _doc()
    fig = plots.shares_figure(doc, ["constant", "pose", "truth"],
                              lines={"table1": {"a fifth": (20, 20)}, "table2": {"paper less 10": (27.5, 24.7)}})
    assert len(fig.axes) == 2
    ax1, ax2 = fig.axes
    # translation bars first, then rotation: constant removes 90 %, pose 70 %, truth 40 % (row i: (1 + i) / 10)
    want = [100 * (1 - (1 + tables.CORRECTED.index(n)) / 10) for n in ("constant", "pose", "truth")]
    assert [len(c) for c in ax1.containers] == [3, 3]
    assert np.allclose([b.get_height() for c in ax1.containers for b in c], want * 2)
    # diamonds: the paper has a pose row only (Table I: 39.9 % translation), none for constant or truth
    diamonds = ax1.lines[0].get_ydata()
    assert np.isnan(diamonds[0]) and np.isnan(diamonds[2])
    assert diamonds[1] == pytest.approx(tables.paper_removed_mean("table1", "pose")["seg_trans_pct"])
    # one black line where both thresholds are equal, one per error where they differ (plus the zero line)
    dashed = lambda ax: [ln for ln in ax.lines if ln.get_linestyle() == "--"]  # noqa: E731
    assert [ln.get_ydata()[0] for ln in dashed(ax1)] == [20]
    assert [ln.get_ydata()[0] for ln in dashed(ax2)] == [27.5, 24.7]
    # a row the paper has not: no diamonds at all
    assert all(ln.get_marker() != "D" for ln in plots.shares_figure(doc, ["truth"], keys=("table1",)).axes[0].lines)


def test_svo_figure_sets_the_svo_beside_the_papers_and_the_distortion_ratio():
    fig = plots.svo_figure(_doc())
    assert len(fig.axes) == 3
    trans, rot, ratio = ([b.get_height() for b in ax.containers[0]] for ax in fig.axes)  # the bars, not the band
    assert trans == [2.88, 2.05, 1.99, 2.0] and rot == [11.18, 7.25, 9.47, 10.0]
    assert np.allclose(ratio, [14.52 / 2.88, 13.74 / 2.05, 14.99 / 1.99, 2.0])
