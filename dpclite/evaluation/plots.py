"""Figures 5-7 of the paper from trajectories (``python -m dpclite paper``; a notebook can call them too).

- :func:`error_figure`: figure 5 (and 7 on distorted images): per test sequence, the c-ATE
  (eq. 31) over frames and the mean segment errors (eq. 32) per segment length, the S-VO
  against the corrected estimates;
- :func:`topdown_figure`: figure 6: the x-z projection (top-down: x right, z forward in the
  first camera frame) of the ground truth, the S-VO and the corrected estimates;
- :func:`removed_figure`: the share of the S-VO's segment errors each fused correction removed,
  per table, beside the paper's DPC-Net (chapter 9);
- :func:`shares_figure` and :func:`svo_figure` (chapter 9.5, one claim each): the shares of a few
  rows with a claim's thresholds, and the S-VO's segment errors beside the paper's;
- :func:`ablation_figure` and :func:`worst_frames_figure` (chapter 6): the S-VO's errors per
  effect of the synthetic world, against the range of real KITTI, and the frames where it
  errs most.

Inputs: ``gt = {seq_id: [N, 4, 4]}`` and ``estimates = {seq_id: {label: [N, 4, 4]}}`` (poses
``T_0i``); each function returns a matplotlib figure (``plt.show()`` it in a notebook,
:func:`save` it elsewhere). Segment errors use the KITTI devkit's convention (a segment
starts every 10 frames).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from dpclite.evaluation.metrics import DEFAULT_LENGTHS, c_ate, evaluate_trajectory
from dpclite.geometry.trajectory import rebase, trajectory_distances


def error_series(est, gt) -> dict:
    """c-ATE per frame (``c_ate_trans_m``, ``c_ate_rot_deg``) and the mean segment errors per length
    (``lengths`` m, ``seg_trans_pct``, ``seg_rot_millideg_per_m``; NaN where no segment fits)."""
    t, r = c_ate(rebase(est), rebase(gt))
    per = evaluate_trajectory(est, gt)["seg_per_length"]
    lengths = np.array([float(k) for k in per])
    return {"c_ate_trans_m": t, "c_ate_rot_deg": r, "lengths": lengths,
            "seg_trans_pct": np.array([v["trans_pct"] for v in per.values()], dtype=float),
            "seg_rot_millideg_per_m": 1000.0 * np.array([v["rot_deg_per_m"] for v in per.values()], dtype=float)}


def error_figure(gt: dict, estimates: dict, title: str = "c-ATE and mean segment errors"):
    """Figure 5 / 7: one row per sequence: c-ATE translation and rotation over frames, mean segment
    errors (translation %, rotation millideg/m) per length."""
    import matplotlib.pyplot as plt

    seqs = list(estimates)
    fig, axes = plt.subplots(len(seqs), 4, figsize=(14, 3.2 * len(seqs)), squeeze=False)
    for row, seq in zip(axes, seqs):
        for label, est in estimates[seq].items():
            s = error_series(est, gt[seq])
            row[0].plot(s["c_ate_trans_m"], label=label)
            row[1].plot(s["c_ate_rot_deg"], label=label)
            row[2].plot(s["lengths"], s["seg_trans_pct"], "o-", label=label)
            row[3].plot(s["lengths"], s["seg_rot_millideg_per_m"], "o-", label=label)
        length = trajectory_distances(gt[seq])[-1]
        if length <= min(DEFAULT_LENGTHS):
            for ax in row[2:]:
                ax.text(0.5, 0.5, f"no segment fits\n({length:.0f} m < {min(DEFAULT_LENGTHS):g} m)",
                        transform=ax.transAxes, ha="center", va="center")
        row[0].set(title=f"{seq}: c-ATE translation", xlabel="frame", ylabel="m")
        row[1].set(title=f"{seq}: c-ATE rotation", xlabel="frame", ylabel="deg")
        row[2].set(title=f"{seq}: segment translation", xlabel="segment length (m)", ylabel="%")
        row[3].set(title=f"{seq}: segment rotation", xlabel="segment length (m)", ylabel="millideg / m")
        row[0].legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def topdown_figure(gt: dict, estimates: dict, title: str = "Top-down projections"):
    """Figure 6: x (right) against z (forward) of every trajectory, in the first camera frame, per sequence."""
    import matplotlib.pyplot as plt

    seqs = list(estimates)
    fig, axes = plt.subplots(1, len(seqs), figsize=(5.5 * len(seqs), 5), squeeze=False)
    for ax, seq in zip(axes[0], seqs):
        p = rebase(gt[seq])[:, :3, 3]
        ax.plot(p[:, 0], p[:, 2], "k-", lw=2, label="ground truth")
        for label, est in estimates[seq].items():
            q = rebase(est)[:, :3, 3]
            ax.plot(q[:, 0], q[:, 2], label=label)
        ax.plot(p[0, 0], p[0, 2], "ko")
        ax.set(title=seq, xlabel="x (m)", ylabel="z (m)")
        ax.set_aspect("equal", adjustable="datalim")  # a straight drive widens the x range, not thins the box
        ax.legend(fontsize=8)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


#: Mean segment errors of stereo VO on real KITTI (translation %, rotation millideg/m): the
#: paper's S-VO on 00 / 02 / 05 (Table I) and libviso2 on 00-10 span about this range.
KITTI_RANGE = {"seg_trans_pct": (1.5, 3.5), "seg_rot_millideg_per_m": (6.0, 15.0)}


def ablation_figure(table: dict, title: str = "The S-VO's error, one effect at a time"):
    """Bars per effect of ``table`` (:func:`dpclite.evaluation.ablation.ablation`'s result): mean
    segment errors (translation, rotation; the real-KITTI range shaded) and per-pair errors."""
    import matplotlib.pyplot as plt

    panels = [("seg_trans_pct", "segment translation (%)"), ("seg_rot_millideg_per_m", "segment rotation (millideg/m)"),
              ("pair_trans_pct", "per-pair translation (%)"), ("pair_rot_deg", "per-pair rotation (deg)")]
    names = list(table)
    fig, axes = plt.subplots(1, len(panels), figsize=(15, 3.6))
    for ax, (key, label) in zip(axes, panels):
        vals = [table[e]["mean"][key] for e in names]
        ax.bar(range(len(names)), vals, color=["0.6" if e == "clean" else "C1" if e == "kitti" else "C0" for e in names])
        if key in KITTI_RANGE:
            lo, hi = KITTI_RANGE[key]
            ax.axhspan(lo, hi, color="C2", alpha=0.15, label="real KITTI (Table I, libviso2)")
            ax.legend(fontsize=8, loc="upper left")
        ax.set_xticks(range(len(names)), names, rotation=45, ha="right")
        ax.set(title=label)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def worst_frames_figure(rows: list[dict], title: str = "Where the S-VO errs most"):
    """One row per entry of ``rows`` (``{"label", "root", "seq", "frame", "trans_m", "rot_deg"}``):
    the left images at ``frame - 1`` and ``frame`` of that sequence, the motion between them the
    one the S-VO got most wrong."""
    import matplotlib.pyplot as plt

    from dpclite.datasets.kitti import Sequence

    fig, axes = plt.subplots(len(rows), 2, figsize=(12, 2.0 * len(rows)), squeeze=False)
    for (a, b), r in zip(axes, rows):
        seq = Sequence(r["root"], r["seq"])
        for ax, i in ((a, r["frame"] - 1), (b, r["frame"])):
            ax.imshow(seq.image(i, 0), cmap="gray", vmin=0, vmax=255)
            ax.axis("off")
            ax.set_title(f"{r['label']}: sequence {r['seq']}, frame {i}", fontsize=9)
        b.text(1.01, 0.5, f"error {r['trans_m'] * 100:.0f} cm,\n{r['rot_deg']:.3f} deg", transform=b.transAxes,
               va="center", fontsize=9)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def removed_figure(tables_doc: dict, title: str = "Share of the S-VO's segment error removed"):
    """Bars: per table of ``tables.json`` (``tables_doc``) and segment error (translation, rotation),
    the share each fused correction removed (mean over the test sequences, eq. 32; negative: worse);
    open diamonds: the paper's mean share over KITTI 00, 02, 05 for the same kind of row."""
    import matplotlib.pyplot as plt

    from dpclite.evaluation import tables as tab

    keys = [k for k in ("table1", "table2") if k in tables_doc]
    names = list(tab.CORRECTED)
    fig, axes = plt.subplots(len(keys), 2, figsize=(11, 3.4 * len(keys)), squeeze=False)
    for row, key in zip(axes, keys):
        table = tables_doc[key]
        got = tab.removed_mean(table)
        for ax, col, label in zip(row, ("seg_trans_pct", "seg_rot_millideg_per_m"), ("translation", "rotation")):
            mean = [got.get(f"{n}/posegraph", {}).get(col, np.nan) for n in names]
            x = np.arange(len(names))
            ax.bar(x, mean, color=["C7", "C7", "C0", "C1", "C2", "C4", "C3"][: len(names)])
            ref = [(tab.paper_removed_mean(key, n) or {}).get(col, np.nan) for n in names]
            ax.plot(x, ref, "D", mfc="none", mec="k", ms=8, label="paper (KITTI 00/02/05, mean)")
            ax.axhline(0, color="k", lw=0.8)
            ax.set_xticks(x, [{"constant": "blind\nconstant", "linear": "blind\nlinear", "truth": "ground\ntruth",
                                "residual": "DPC-Net\nresidual"}.get(
                n, f"DPC-Net\n{n}") for n in names])
            ax.set_ylabel("removed (%)")
            ax.set_title(f"{table['title'].replace(' (this run)', '')}: segment error, {label}")
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.suptitle(title)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    fig.legend(handles, labels, loc="upper right", fontsize=8)
    return fig


SEG_COLUMNS = (("seg_trans_pct", "translation"), ("seg_rot_millideg_per_m", "rotation"))


def shares_figure(tables_doc: dict, rows, keys=("table1", "table2"), lines: dict | None = None,
                  title: str = "Share of the S-VO's segment error removed"):
    """One panel per table of ``keys``: for each row of ``rows`` (names of ``tables.CORRECTED``) two bars,
    the share of the translational and of the rotational segment error its fused correction removed
    (mean over the test sequences); open diamonds: the paper's mean for the same kind of row;
    ``lines = {table_key: {label: (translation %, rotation %)}}``: a claim's thresholds, dashed (one
    black line where both are equal, else one per error in the bars' colours)."""
    import matplotlib.pyplot as plt

    from dpclite.evaluation import tables as tab

    rows, keys = list(rows), [k for k in keys if k in tables_doc]
    fig, axes = plt.subplots(1, len(keys), figsize=(1.0 + 1.5 * len(rows) * len(keys) + 1.5 * len(keys), 3.4),
                             squeeze=False)
    x, w = np.arange(len(rows)), 0.38
    for ax, key in zip(axes[0], keys):
        got = tab.removed_mean(tables_doc[key])
        for j, (col, label) in enumerate(SEG_COLUMNS):
            xj = x + (j - 0.5) * w
            ax.bar(xj, [got.get(f"{n}/posegraph", {}).get(col, np.nan) for n in rows], w, color=f"C{j}", label=label)
            ref = np.array([(tab.paper_removed_mean(key, n) or {}).get(col, np.nan) for n in rows], dtype=float)
            if np.isfinite(ref).any():
                ax.plot(xj, ref, "D", mfc="none", mec="k", ms=7, label="the paper (KITTI 00/02/05, mean)" if j else None)
        styles = iter(("--", ":", "-."))
        for label, (t, r) in (lines or {}).get(key, {}).items():
            ls = next(styles)
            if t == r:
                ax.axhline(t, color="k", ls=ls, lw=1, label=label)
            else:
                for j, v in enumerate((t, r)):
                    ax.axhline(v, color=f"C{j}", ls=ls, lw=1, label=f"{label}, {SEG_COLUMNS[j][1]}")
        ax.axhline(0, color="k", lw=0.6)
        lo, hi = ax.get_ylim()
        ax.set_ylim(lo, hi + 0.45 * (hi - lo))  # room above the bars for the legend
        ax.set_xticks(x, rows)
        ax.set_xlim(-0.7, len(rows) - 0.3)
        ax.set(title=tables_doc[key]["title"].replace(" (this run)", ""), xlabel="fused correction",
               ylabel="segment error removed (%)")
        ax.legend(fontsize=7, loc="upper center", ncol=2)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def svo_figure(tables_doc: dict, title: str = "The S-VO's segment errors beside the paper's S-VO"):
    """Three panels: the undistorted S-VO's mean segment errors (translation %, rotation millideg/m;
    ``table1``, mean over the test sequences) beside the paper's S-VO on 00, 02, 05, the band within a
    factor of two of the paper's shaded; and the translational error on distorted images over that on
    undistorted ones (``table2``'s ``svo`` and ``svo-undistorted`` rows) beside the paper's ratio."""
    import matplotlib.pyplot as plt

    from dpclite.evaluation import tables as tab

    def ours(key, row, col):
        return float(np.mean([s["rows"][row][col] for s in tables_doc[key]["sequences"].values()]))

    paper = {s: rows["S-VO"] for s, (_, rows) in tab.PAPER["table1"].items()}
    paper2 = {s: rows["S-VO"] for s, (_, rows) in tab.PAPER["table2"].items()}
    names = [f"paper {s}" for s in paper] + ["this run"]
    colors = ["0.6"] * len(paper) + ["C0"]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.4))
    for ax, (k, (col, label)), unit in zip(axes, enumerate(SEG_COLUMNS, start=2), ("%", "millideg / m")):
        ref = [v[k] for v in paper.values()]
        ax.bar(names, ref + [ours("table1", "svo", col)], color=colors)
        ax.axhspan(0.5 * min(ref), 2 * max(ref), color="C2", alpha=0.15, zorder=0,
                   label="within a factor of two of the paper's")
        ax.set(title=f"undistorted: segment {label}", ylabel=f"mean segment error ({unit})")
        ax.legend(fontsize=7)
    ratio = [paper2[s][2] / paper[s][2] for s in paper]
    if "table2" in tables_doc:
        ratio.append(ours("table2", "svo", "seg_trans_pct") / ours("table2", "svo-undistorted", "seg_trans_pct"))
    axes[2].bar(names[:len(ratio)], ratio, color=colors[:len(ratio)])
    axes[2].axhline(1.5, color="k", ls="--", lw=1, label="1.5")
    axes[2].set(title="distorted / undistorted, translation", ylabel="ratio of the segment errors (-)")
    axes[2].legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    return fig


def save(fig, path) -> Path:
    """Write ``fig`` as PNG to ``path`` and close it."""
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
