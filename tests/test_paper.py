"""``python -m dpclite paper``: Tables I-II (Markdown, JSON), figures 5-7, and the whole pipeline on a tiny world."""

from __future__ import annotations

import io
import json
import math
import os
import time
from pathlib import Path

import numpy as np
import pytest
import torch

from dpclite import paper
from dpclite.evaluation import plots, tables
from dpclite.geometry.lie import se3_exp

ROW_KEYS = ["svo"] + [f"{c}/{f}" for c in tables.CORRECTED for f in ("posegraph", "none")]


def _metrics(scale: float) -> dict:
    return {"m_ate_trans_m": 1.5 * scale, "m_ate_rot_deg": 0.25 * scale, "seg_trans_pct": math.nan,
            "seg_rot_millideg_per_m": 12.345 * scale, "c_ate_trans_m": 9.0, "c_ate_rot_deg": 1.0, "n_segments": 0}


def _table(kitti: bool, seq: str = "02", distorted: bool = False) -> dict:
    keys = ["svo", "svo-undistorted"] + ROW_KEYS[1:] if distorted else ROW_KEYS
    rows = {k: _metrics(1.0 + i) for i, k in enumerate(keys)}
    return {"title": "Table X", "caption": "segments every 10 frames (KITTI devkit)", "experiment": "plain",
            "kitti": kitti, "seg_step": 10,
            "sequences": {seq: {"label": seq, "length_m": 1234.0, "rows": rows}}}


def test_paper_numbers_match_the_latex_source():
    tex = Path(os.environ.get("DPCLITE_PAPER_TEX", "/nonexistent"))
    if not tex.is_file():
        pytest.skip("set DPCLITE_PAPER_TEX to the paper's dpc-net.tex to check the copied numbers")
    assert tables.parse_paper_tables(tex.read_text()) == tables.PAPER


def test_json_has_every_row_null_for_nan_and_the_papers_row():
    doc = json.loads(tables.tables_json({"table1": _table(kitti=True, seq="00")}))  # strict JSON: no NaN
    rows = doc["table1"]["sequences"]["00"]["rows"]
    assert list(rows) == ROW_KEYS
    assert rows["svo"]["seg_trans_pct"] is None and rows["svo"]["m_ate_trans_m"] == 1.5
    assert rows["pose/none"]["fuse"] == "none" and rows["pose/posegraph"]["estimator"] == "S-VO + DPC-Net"
    # on KITTI the paper's numbers are those of the same sequence and kind of row
    assert rows["pose/posegraph"]["paper"] == {"00": {"m_ate_trans_m": 15.68, "m_ate_rot_deg": 3.07,
                                                      "seg_trans_pct": 1.62, "seg_rot_millideg_per_m": 5.59}}
    assert rows["linear/posegraph"]["paper"] is None and rows["truth/none"]["paper"] is None
    # elsewhere all three of the paper's sequences, as a reference
    ref = json.loads(tables.tables_json({"table1": _table(kitti=False)}))["table1"]["sequences"]["02"]["rows"]
    assert sorted(ref["svo"]["paper"]) == ["00", "02", "05"]
    assert ref["yaw/none"]["paper"]["05"]["m_ate_trans_m"] == 18.37


def test_markdown_layout():
    md = tables.table_markdown("table1", _table(kitti=True, seq="00"))
    lines = [ln for ln in md.splitlines() if ln.startswith("|")]
    fused, unfused = md.split("## The same corrections unfused")
    n_cols = 3 + 2 * len(tables.COLUMNS)
    assert all(ln.count("|") == n_cols + 1 for ln in lines)
    body = [ln.split("|")[1:-1] for ln in fused.splitlines() if ln.startswith("| ") and "Sequence" not in ln]
    # the S-VO, the blind pair, the three DPC-Net losses, the residual network, the ground truth (fused),
    # the paper's dense row
    residual = "Residual (linear + images, beyond the paper)"
    assert [c[2].strip() for c in body] == ["---", "Constant", "Linear", "Pose", "Rotation", "Yaw", residual,
                                             "Pose (perfect)", "---"]
    assert body[0][0].strip() == "00 (1.2 km)" and body[1][0].strip() == ""
    assert [c.strip() for c in body[0][3:]] == ["1.50", "0.250", "—", "12.35", "60.22", "18.25", "2.88", "11.18"]
    assert "Dense" in body[-1][1] and body[-1][3].strip() == "" and body[-1][-1].strip() == "5.42"
    un = [ln.split("|")[1:-1] for ln in unfused.splitlines() if ln.startswith("| ") and "Sequence" not in ln]
    assert [c[2].strip() for c in un] == ["Constant", "Linear", "Pose", "Rotation", "Yaw", residual, "Pose (perfect)"]
    res = next(ln for ln in md.splitlines() if residual in ln).split("|")[1:-1]
    assert all(c.strip() == "" for c in res[-4:])  # the paper has no residual row
    # Table II: the undistorted S-VO row; no yaw in the paper's Table II
    md2 = tables.table_markdown("table2", _table(kitti=False, distorted=True))
    row = next(ln for ln in md2.splitlines() if "undistorted images" in ln).split("|")[1:-1]
    assert all(c.strip() == "" for c in row[-4:])
    yaw = next(ln for ln in md2.splitlines() if "| Yaw |" in ln).split("|")[1:-1]
    assert all(c.strip() == "" for c in yaw[-4:])
    pose = next(ln for ln in md2.splitlines() if "| Pose |" in ln).split("|")[1:-1]
    assert pose[-4].strip() == "114.35 / 196.90 / 47.50"


def _fake_trajectory(rng, n: int, noise: float) -> np.ndarray:
    xi = np.zeros((n - 1, 6))
    xi[:, 2] = 1.2
    xi[:, 4] = 0.02
    xi += noise * rng.standard_normal(xi.shape)
    poses = [np.eye(4)]
    for step in se3_exp(xi):
        poses.append(poses[-1] @ step)
    return np.stack(poses)


def test_figures_write_pngs(rng, tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    gt = {"00": _fake_trajectory(rng, 120, 0.0)}  # 143 m: the 100 m segments fit
    est = {s: {"S-VO": _fake_trajectory(rng, 120, 0.01), "corrected": _fake_trajectory(rng, 120, 0.002)}
           for s in gt}
    series = plots.error_series(est["00"]["S-VO"], gt["00"])
    assert series["c_ate_trans_m"].shape == (120,) and np.isfinite(series["seg_trans_pct"][0])
    for name, fig in (("f5", plots.error_figure(gt, est)), ("f6", plots.topdown_figure(gt, est))):
        path = plots.save(fig, tmp_path / f"{name}.png")
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and path.stat().st_size > 10_000


def test_bad_input_is_one_line_and_exit_code_2(tmp_path, monkeypatch, capsys):
    from dpclite.__main__ import main

    monkeypatch.setenv("DPCLITE_DATA", str(tmp_path / "data"))
    (tmp_path / "file").write_text("x")
    for argv, needle in ((["--kitti", str(tmp_path / "nowhere")], "nowhere"),
                         (["--kitti", str(tmp_path), "--epochs", "0"], "--epochs"),
                         (["--kitti", str(tmp_path), "--max-samples", "0"], "--max-samples"),
                         (["--kitti", str(tmp_path), "--ensemble", "0"], "--ensemble"),
                         (["--kitti", str(tmp_path), "--trim", "0"], "--trim"),
                         (["--kitti", str(tmp_path), "--trim", "nan"], "--trim"),
                         (["--kitti", str(tmp_path), "--trim-choices", "none", "0"], "--trim-choices"),
                         (["--kitti", str(tmp_path), "--trim-choices", "3"], "--trim-choices"),
                         (["--kitti", str(tmp_path), "--trim-choices", "3", "3"], "--trim-choices"),
                         (["--kitti", str(tmp_path), "--trim-choices", "none", "x"], "--trim-choices"),
                         (["--kitti", str(tmp_path), "--trim", "3", "--trim-choices", "none", "3"], "--trim-choices"),
                         (["--kitti", str(tmp_path), "--out", str(tmp_path / "file")], "file")):  # last --out wins
        assert main(["paper", "--out", str(tmp_path / "results"), *argv]) == 2, argv
        last = capsys.readouterr().err.strip().splitlines()[-1]
        assert last.startswith("dpclite paper: error") and needle in last, last
    assert not (tmp_path / "results").exists()  # nothing written on bad input


@pytest.mark.slow
def test_paper_end_to_end_and_a_second_run_reuses_the_models(tiny_world, tmp_path, monkeypatch, capsys):
    from dpclite.__main__ import main

    torch.set_num_threads(2)
    monkeypatch.setenv("DPCLITE_DATA", str(tmp_path / "data"))
    monkeypatch.delenv("DPCLITE_KITTI", raising=False)
    out = tmp_path / "results"
    argv = ["paper", "--kitti", str(tiny_world), "--out", str(out), "--epochs", "1"]
    t0 = time.perf_counter()
    assert main(argv) == 0
    first_s = time.perf_counter() - t0
    err = capsys.readouterr().err
    assert "not every sequence has colour images" in err and "paper: train:" in err
    for name in ("table1.md", "table2.md", "tables.json", "removed.md", "figure5.png", "figure6.png", "figure7.png", "removed.png", "README.md"):
        assert (out / name).stat().st_size > 0, name
    doc = json.loads((out / "tables.json").read_text())
    rows1 = doc["table1"]["sequences"]["02"]["rows"]
    rows2 = doc["table2"]["sequences"]["02"]["rows"]
    assert list(rows1) == ROW_KEYS and list(rows2) == ["svo", "svo-undistorted"] + ROW_KEYS[1:]
    assert [rows2["svo-undistorted"][k] for k in tables.COLUMNS] == [rows1["svo"][k] for k in tables.COLUMNS]
    # the perfect corrector, unfused, puts every window end on the ground truth: far below the S-VO
    for rows in (rows1, rows2):
        assert rows["truth/none"]["m_ate_trans_m"] < 0.5 * rows["svo"]["m_ate_trans_m"]
    md = (out / "table1.md").read_text()
    assert md.count("| 02 (") == 2 and "every 10 frames" in md
    models = sorted((tmp_path / "data" / "models").glob("*.pt"))  # the cache the chapters share
    assert len(models) == 12  # 6 correctors x 2 experiments
    assert not list((tmp_path / "data" / "models").glob("*.last"))  # every run finished
    nets = [p for p in models if p.name.startswith("dpcnet-")]
    assert len(nets) == 8  # pose, rotation, yaw, residual x 2 experiments
    stamps = {p: p.stat().st_mtime_ns for p in models}

    t0 = time.perf_counter()
    assert main(argv) == 0
    second_s = time.perf_counter() - t0
    err = capsys.readouterr().err
    assert "trained" not in err and "fitted" not in err and err.count("reused") == 12
    assert {p: p.stat().st_mtime_ns for p in models} == stamps
    assert second_s < 0.7 * first_s, (first_s, second_s)
    readme = (out / "README.md").read_text()
    assert "python -m dpclite paper" in readme and "--epochs 1" in readme and "| train |" in readme
    # the camera and Sigma_v it used, said in words; the command names the camera it resolved to
    assert "--camera gray" in readme and "the gray pair" in readme
    assert "`--sigma-v training`, the spread of the VO's frame-to-frame errors on the training sequences" in readme
    assert "trained on every training window (as the paper)" in readme and "--trim" not in readme
    assert "| 02 | 01 | 00 |" in readme  # the fold: test, validation, training

    # the screen chosen per fold and corrector on the validation sequence: every window or K = 3
    out3 = tmp_path / "results-choice"
    assert main(["paper", "--kitti", str(tiny_world), "--out", str(out3), "--epochs", "1",
                 "--trim-choices", "none", "3"]) == 0
    err = capsys.readouterr().err
    assert err.count("reused") == 12 and err.count("trained") == 8 and err.count("fitted") == 4  # the K = 3 ones new
    assert len(list((tmp_path / "data" / "models").glob("*.pt"))) == 24
    readme = (out3 / "README.md").read_text()
    assert "--trim-choices none 3" in readme and "chosen per fold on the validation sequence" in readme
    assert readme.count("chosen on validation 01") == 12  # 6 correctors x 2 experiments, one fold
    assert "## Screen chosen on validation" in readme and "| plain | 02 | pose |" in readme

    # an ensemble of seeds 0 and 1: the seed-0 networks and the blind correctors reused, the seed-1 networks trained
    out_e = tmp_path / "results-ensemble"
    assert main(argv[:4] + [str(out_e), "--epochs", "1", "--ensemble", "2"]) == 0
    err = capsys.readouterr().err
    assert err.count("reused") == 12 and err.count("trained") == 8 and "fitted" not in err
    readme = (out_e / "README.md").read_text()
    assert "--ensemble 2" in readme and "mean correction of 2 networks trained with seeds 0-1" in readme
    assert readme.count("ensemble of 2 (seeds 0-1)") == 8  # pose, rotation, yaw, residual x 2 experiments
    doc_e = json.loads((out_e / "tables.json").read_text())
    assert doc_e["table1"]["sequences"]["02"]["rows"]["linear/posegraph"] == rows1["linear/posegraph"]


def test_the_screen_is_chosen_by_the_mean_share_removed_on_validation():
    from dpclite import paper

    shares = {None: (10.0, -30.0), 3.0: (5.0, 2.0), 5.0: (-1.0, 8.0)}  # (translation, rotation) % removed
    assert paper.best_choice(shares) == 3.0  # means -10, 3.5, 3.5: the first of the best
    assert paper.best_choice({None: (float("nan"), 1.0), 3.0: (0.0, 0.5)}) == 3.0  # a NaN never wins
    assert paper.parse_trim_choices(["none", "3", "2.5"]) == [None, 3.0, 2.5]
    with pytest.raises(ValueError, match="--trim-choices"):
        paper.parse_trim_choices(["none", "-1"])


def test_the_command_and_readme_name_the_gross_failure_screen():
    import argparse

    from dpclite import paper

    parser = argparse.ArgumentParser()
    paper.add_arguments(parser)
    args = parser.parse_args(["--trim", "5", "--scale", "small"])
    args.epochs, args.camera = 4, "gray"
    assert "--trim 5" in paper.command(args)
    args.trim = None
    assert "--trim" not in paper.command(args)
    args.trim_choices = [None, 3.0]
    assert "--trim-choices none 3" in paper.command(args)


def test_share_removed_is_against_the_svo_row_and_the_papers_means_are_its_claims():
    assert tables.removed_pct(2.0, 0.5) == 75.0 and tables.removed_pct(2.0, 3.0) == -50.0
    assert math.isnan(tables.removed_pct(math.nan, 1.0)) and math.isnan(tables.removed_pct(None, 1.0))
    assert math.isnan(tables.removed_pct(0.0, 1.0))
    # the paper's claims in its text: DPC-Net (pose) removes about 40 % / 44 % of the segment errors
    # on KITTI (Table I) and 50 % / 35 % on distorted KITTI (Table II), means over 00, 02 and 05
    for key, (trans, rot) in (("table1", (40, 44)), ("table2", (50, 35))):
        mean = tables.paper_removed(key)["Pose"]["mean"]
        assert abs(mean["seg_trans_pct"] - trans) < 1 and abs(mean["seg_rot_millideg_per_m"] - rot) < 1, key
    assert abs(tables.paper_removed("table1")["Pose"]["00"]["seg_trans_pct"] - 100 * (1 - 1.62 / 2.88)) < 1e-9
    doc = json.loads(tables.tables_json({"table1": _table(kitti=False)}))["table1"]
    got = tables.removed(doc)["02"]
    assert "svo" not in got and set(got) == set(ROW_KEYS[1:])
    # _table's row i has metrics scaled by 1 + i: row 1 (constant/posegraph) doubles the S-VO's m-ATE
    assert got["constant/posegraph"]["m_ate_trans_m"] == -100.0
    assert math.isnan(got["constant/posegraph"]["seg_trans_pct"])  # no segment: undefined, not 0
    md = tables.removed_markdown({"table1": doc})
    assert "| 02 | blind: Constant | -100 | — | -100 |" in md and "| +40 | +44 |" in md


def test_paper_run_from_python_rejects_unknown_options(tmp_path):
    from dpclite import paper

    with pytest.raises(TypeError, match="sigma_v"):
        paper.run(tmp_path / "r", sigma="vo")
    assert not (tmp_path / "r").exists()


def test_removed_figure_draws_the_fused_shares_and_the_papers_means():
    import matplotlib

    matplotlib.use("Agg")
    doc = json.loads(tables.tables_json({"table1": _table(kitti=False), "table2": _table(kitti=False, distorted=True)}))
    for key in ("table1", "table2"):  # give every row a segment error: row i is 1 + i times the S-VO's
        for i, row in enumerate(doc[key]["sequences"]["02"]["rows"].values()):
            row["seg_trans_pct"] = 2.0 * (1 + i)
    fig = plots.removed_figure(doc)
    ax = fig.axes[0]  # Table I, translation
    heights = [b.get_height() for b in ax.patches]
    want = [tables.removed(doc["table1"])["02"][f"{n}/posegraph"]["seg_trans_pct"] for n in tables.CORRECTED]
    assert np.allclose(heights, want)
    diamonds = ax.lines[0].get_ydata()
    assert abs(diamonds[tables.CORRECTED.index("pose")] - 39.9) < 0.1 and np.isnan(diamonds[0])
    assert len(fig.axes) == 4


def test_the_camera_defaults_to_colour_only_where_every_sequence_has_it(tiny_world, tiny_world_with_colour):
    import io

    log = paper.Stages(io.StringIO())
    assert paper._camera(tiny_world, None, log) == "gray" and "not every sequence" in log.stream.getvalue()
    assert paper._camera(tiny_world, "colour", log) == "gray"  # asked for, not there: gray, said
    quiet = paper.Stages(io.StringIO())
    assert paper._camera(tiny_world, "gray", quiet) == "gray" and quiet.stream.getvalue() == ""
    assert paper._camera(tiny_world_with_colour, None, quiet) == "colour"
    assert paper._camera(tiny_world_with_colour, "gray", quiet) == "gray"
    assert quiet.stream.getvalue() == ""


def test_removed_has_the_mean_over_the_test_sequences_beside_the_papers_mean():
    one = json.loads(tables.tables_json({"table1": _table(kitti=False)}))["table1"]
    two = json.loads(tables.tables_json({"table1": _table(kitti=False, seq="05")}))["table1"]
    for i, row in enumerate(two["sequences"]["05"]["rows"].values()):  # 05: row i has 1 + i/2 times the S-VO's m-ATE
        row["m_ate_trans_m"] = 1.5 * (1 + 0.5 * i)
    both = dict(one, sequences={**one["sequences"], **two["sequences"]})
    mean = tables.removed_mean(both)
    # constant/posegraph (row 1): -100 % on 02, -50 % on 05; segment errors undefined on both
    assert mean["constant/posegraph"]["m_ate_trans_m"] == -75.0
    assert math.isnan(mean["constant/posegraph"]["seg_trans_pct"])
    md = tables.removed_markdown({"table1": both})
    assert "| mean of 2 (02, 05) | blind: Constant | -75 | — |" in md
    assert "mean of" not in tables.removed_markdown({"table1": one})  # one test sequence: no mean row


def test_test_sequences_are_chosen_by_name_and_checked_before_any_work(tiny_world, tmp_path, monkeypatch, capsys):
    import argparse

    from dpclite.__main__ import main

    monkeypatch.setenv("DPCLITE_DATA", str(tmp_path / "data"))
    for bad, needle in ((["07"], "07"), (["01", "01"], "twice")):
        assert main(["paper", "--kitti", str(tiny_world), "--out", str(tmp_path / "r"), "--test", *bad]) == 2
        last = capsys.readouterr().err.strip().splitlines()[-1]
        assert last.startswith("dpclite paper: error") and "--test" in last and needle in last, last
    assert not (tmp_path / "r").exists() and not (tmp_path / "data" / "models").exists()
    parser = argparse.ArgumentParser()
    paper.add_arguments(parser)
    args = parser.parse_args(["--test", "01", "03", "--scale", "small"])
    args.epochs, args.camera = 4, "gray"
    assert "--test 01 03" in paper.command(args)
    args.test = None
    assert "--test" not in paper.command(args)


def test_figures_leave_the_callers_matplotlib_backend(tmp_path):
    """paper.run from a notebook draws its PNGs off screen, then hands the notebook its own backend back
    (switching the process to Agg for good hid every later figure of chapter 9)."""
    import matplotlib
    import matplotlib.pyplot as plt

    doc = json.loads(tables.tables_json({"table1": _table(kitti=False), "table2": _table(kitti=False, distorted=True)}))
    for key in ("table1", "table2"):
        for i, row in enumerate(doc[key]["sequences"]["02"]["rows"].values()):
            row["seg_trans_pct"] = 2.0 * (1 + i)
    before = matplotlib.get_backend()
    plt.switch_backend("svg")  # a backend other than Agg: left as it is
    try:
        written = paper.figures({}, doc, tmp_path, paper.Stages(stream=io.StringIO()))
        assert matplotlib.get_backend() == "svg"
        assert [p.name for p in written] == ["removed.png"] and written[0].read_bytes()[:4] == b"\x89PNG"
    finally:
        plt.switch_backend(before)


def test_figures_draw_off_screen_under_a_window_toolkit_and_restore_it(tmp_path, monkeypatch):
    """Under a GUI backend the figures are drawn with Agg (no window, no display needed), then the caller's
    backend comes back."""
    import matplotlib.pyplot as plt

    seen = []
    monkeypatch.setattr(plt, "get_backend", lambda: "TkAgg")
    monkeypatch.setattr(plt, "switch_backend", seen.append)
    stages = paper.Stages(stream=io.StringIO())
    monkeypatch.setattr(stages, "run", lambda stage, what, fn: seen.append("draw") or [])
    paper.figures({}, {}, tmp_path, stages)
    assert seen == ["Agg", "draw", "TkAgg"]
