"""The positive control (dpclite.learning.positive_control): a planted correction that only the images reveal."""

from __future__ import annotations

import json
import os

import cv2
import numpy as np
import pytest
import torch

from dpclite.datasets.kitti import Sequence, list_sequences, read_poses
from dpclite.geometry.lie import se3_exp, se3_inv, se3_log
from dpclite.learning import positive_control as pc

torch.set_num_threads(2)


def yaw_matrix(a: float) -> np.ndarray:
    """``exp([0, 0, 0, 0, a, 0]^)`` written out: a rotation by ``a`` about y."""
    T = np.eye(4)
    T[0, 0] = T[2, 2] = np.cos(a)
    T[0, 2], T[2, 0] = np.sin(a), -np.sin(a)
    return T


def brightness_z(seq_dir, n: int) -> np.ndarray:
    b = np.array([cv2.imread(str(seq_dir / "image_0" / f"{i:06d}.png"), cv2.IMREAD_UNCHANGED).mean() for i in range(n)])
    return (b - b.mean()) / b.std()


@pytest.fixture
def tiny_copy(tiny_world, tmp_path, monkeypatch):
    """The tiny world's sequences 00 and 01 planted at 5 mrad, in a fresh folder (and a fresh data folder)."""
    monkeypatch.setenv("DPCLITE_DATA", str(tmp_path / "data"))
    return pc.plant(tiny_world, tmp_path / "planted", ["00", "01"], 0.005)


# --------------------------------------------------------------------------- plant
def test_the_copy_links_the_images_and_carries_the_planted_poses(tiny_world, tiny_copy):
    assert list_sequences(tiny_copy) == ["00", "01"]
    for s in ("00", "01"):
        src, dst = tiny_world / "sequences" / s, tiny_copy / "sequences" / s
        names = sorted(p.relative_to(src).as_posix() for p in src.rglob("*") if p.is_file())
        assert names == sorted(p.relative_to(dst).as_posix() for p in dst.rglob("*") if p.is_file())
        for name in names:  # the same files (hard links), not symbolic links
            assert not (dst / name).is_symlink() and os.path.samefile(src / name, dst / name), name
        G = read_poses(tiny_world / "poses" / f"{s}.txt")
        Gp = read_poses(tiny_copy / "poses" / f"{s}.txt")
        n = len(list((src / "image_0").iterdir()))
        z = pc.read_carrier(tiny_copy, s)  # as planted: the manifest keeps z to 6 decimals ...
        np.testing.assert_allclose(z, brightness_z(src, n), atol=1e-6)  # ... and it is the standardised brightness
        psi = 0.005 * z
        expected = np.stack([G[k] @ yaw_matrix(psi[k]) for k in range(n)])
        expected = se3_inv(expected[0]) @ expected  # re-based: KITTI's first pose is the identity
        np.testing.assert_allclose(Gp[:n], expected, atol=1e-10)
        np.testing.assert_allclose(Gp[0], np.eye(4), atol=1e-12)
        assert np.abs(psi).max() > 1e-3  # the plant is there
        # every relative motion is R_i^-1 T_ij R_j
        i, j = 3, 7
        np.testing.assert_allclose(se3_inv(Gp[i]) @ Gp[j],
                                   yaw_matrix(-psi[i]) @ se3_inv(G[i]) @ G[j] @ yaw_matrix(psi[j]), atol=1e-9)
    manifest = json.loads((tiny_copy / "manifest.json").read_text())
    assert manifest["scale_rad"] == 0.005 and manifest["sequences"] == ["00", "01"] and manifest["camera"] == "gray"
    assert Sequence(tiny_copy, "00").n_frames == Sequence(tiny_world, "00").n_frames


def test_plant_is_cached_and_rebuilt_for_other_parameters(tiny_world, tiny_copy, tmp_path):
    pose_file = tiny_copy / "poses" / "00.txt"
    stamp = pose_file.stat().st_mtime_ns
    assert pc.plant(tiny_world, tiny_copy, ["00", "01"], 0.005) == tiny_copy
    assert pose_file.stat().st_mtime_ns == stamp  # reused, not rewritten
    before = read_poses(pose_file)
    pc.plant(tiny_world, tiny_copy, ["00", "01"], 0.002)  # another scale: rebuilt
    after = read_poses(pose_file)
    assert json.loads((tiny_copy / "manifest.json").read_text())["scale_rad"] == 0.002
    assert not np.allclose(before, after)
    pc.plant(tiny_world, tiny_copy, ["00"], 0.002)  # other sequences: only those
    assert list_sequences(tiny_copy) == ["00"] and not (tiny_copy / "poses" / "01.txt").exists()
    (tiny_copy / "sequences" / "00" / "image_1" / "000003.png").unlink()  # a damaged copy is rebuilt
    pc.plant(tiny_world, tiny_copy, ["00"], 0.002)
    assert (tiny_copy / "sequences" / "00" / "image_1" / "000003.png").is_file()


def test_the_vo_cache_hits_on_the_copy(tiny_world, tiny_copy):
    from dpclite.odometry.vo import _cache_path, run_vo

    orig, copy = Sequence(tiny_world, "01"), Sequence(tiny_copy, "01")
    first = run_vo(orig, (0, 8), cache=True)
    assert not first.from_cache
    again = run_vo(copy, (0, 8), cache=True)
    assert again.from_cache, "the S-VO on the planted copy must be read from the original's cache"
    np.testing.assert_array_equal(again.poses, first.poses)
    from dpclite.odometry.vo import VOParams

    assert _cache_path(copy, (0, 8), "gray", VOParams()) == _cache_path(orig, (0, 8), "gray", VOParams())


def test_the_model_cache_key_sees_the_copys_images_and_poses(tiny_world, tiny_copy):
    """The copy's files are all under its root (hard links), so the course's model cache keys on them."""
    from dpclite import experiment
    from dpclite.cache import dataset_files

    files = dataset_files(tiny_copy, ["00"])
    assert sum("image_0" in str(f) for f in files) == 40 and any(str(f).endswith("poses/00.txt") for f in files)
    fold = experiment.Fold(("00",), "01", ("01",))
    cfg = experiment.train_config("constant", scale="small")
    assert experiment.corrector_path(tiny_copy, fold, cfg) != experiment.corrector_path(tiny_world, fold, cfg)


def test_plant_rejects_bad_input_naming_what_is_wrong(tiny_world, tmp_path):
    with pytest.raises(FileNotFoundError, match="no sequence 07"):
        pc.plant(tiny_world, tmp_path / "a", ["00", "07"], 0.005)
    for bad in (0.0, -0.001, float("nan"), float("inf"), 0.5, "x", None):
        with pytest.raises(ValueError, match="scale_rad"):
            pc.plant(tiny_world, tmp_path / "b", ["00"], bad)
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="holds something else"):
        pc.plant(tiny_world, other, ["00"], 0.005)
    assert (other / "notes.txt").read_text() == "mine"
    (other / "manifest.json").write_text(json.dumps({"sim_version": 2}))  # another builder's manifest
    with pytest.raises(ValueError, match="holds something else"):
        pc.plant(tiny_world, other, ["00"], 0.005)
    with pytest.raises(ValueError, match="inside its source"):
        pc.plant(tiny_world, tiny_world / "planted", ["00"], 0.005)
    with pytest.raises(ValueError, match="holds the source"):
        pc.plant(tiny_world, tiny_world.parent, ["00"], 0.005)
    with pytest.raises(ValueError, match="camera"):
        pc.plant(tiny_world, tmp_path / "c", ["00"], 0.005, camera="infrared")
    with pytest.raises(FileNotFoundError, match="colour"):  # the tiny world renders the gray pair only
        pc.plant(tiny_world, tmp_path / "d", ["00"], 0.005, camera="colour")
    with pytest.raises(ValueError, match="twice"):
        pc.plant(tiny_world, tmp_path / "e", ["00", "0"], 0.005)
    with pytest.raises(FileNotFoundError, match="sequences"):
        pc.plant(tmp_path / "nowhere", tmp_path / "f", ["00"], 0.005)


# --------------------------------------------------------------------------- the planted part
def random_trajectory(rng, n: int) -> np.ndarray:
    xi = np.zeros((n - 1, 6))
    xi[:, 2] = 1.0 + 0.2 * rng.standard_normal(n - 1)   # forward
    xi[:, :2] = 0.05 * rng.standard_normal((n - 1, 2))
    xi[:, 3:] = 0.02 * rng.standard_normal((n - 1, 3))
    G = [np.eye(4)]
    for x in se3_exp(xi):
        G.append(G[-1] @ x)
    return np.stack(G)


def test_the_planted_part_is_R_i_inverse_T_ij_R_j_T_ij_inverse(rng):
    n, dp = 30, 4
    G = random_trajectory(rng, n)
    psi = 0.004 * rng.standard_normal(n)
    Gp = pc.planted_poses(G, psi)
    starts = np.arange(0, n - dp, 3)
    got = pc.planted_part(G, Gp, dp, starts)
    for k, i in enumerate(starts):  # independently: the rotations written out
        j = i + dp
        T = np.linalg.inv(G[i]) @ G[j]
        want = se3_log(yaw_matrix(-psi[i]) @ T @ yaw_matrix(psi[j]) @ np.linalg.inv(T))
        np.testing.assert_allclose(got[k], want, atol=1e-10)
    # first order: the rotation is (psi_j - psi_i) about y, the translation -psi_j (C_ij y) x t_ij, sideways
    T = np.linalg.inv(G[starts]) @ G[starts + dp]
    np.testing.assert_allclose(got[:, 4], psi[starts + dp] - psi[starts], atol=2e-4)
    side = -psi[starts + dp][:, None] * np.cross(T[:, :3, 1], T[:, :3, 3])
    np.testing.assert_allclose(got[:, :3], side, atol=2e-2 * np.abs(side).max())
    # a straight drive: exactly the yaw difference, nothing else in rotation
    straight = np.tile(np.eye(4), (n, 1, 1))
    straight[:, 2, 3] = np.arange(n)
    part = pc.planted_part(straight, pc.planted_poses(straight, psi), dp, starts)
    np.testing.assert_allclose(part[:, 4], psi[starts + dp] - psi[starts], atol=1e-12)
    np.testing.assert_allclose(part[:, [3, 5]], 0.0, atol=1e-12)


def test_the_planted_part_is_zero_without_a_plant(rng):
    G = random_trajectory(rng, 20)
    # zero to rounding (T T^-1 in float64)
    np.testing.assert_allclose(pc.planted_part(G, G, 4, np.arange(0, 16, 4)), 0.0, atol=1e-13)
    np.testing.assert_allclose(pc.planted_part(G, pc.planted_poses(G, np.zeros(20)), 3, np.arange(16)), 0.0, atol=1e-12)
    # a re-based ground truth changes no relative motion, so no planted part either
    np.testing.assert_allclose(pc.planted_part(G, se3_inv(G[5]) @ G, 2, np.arange(10)), 0.0, atol=1e-9)


def test_planted_part_rejects_bad_input(rng):
    G = random_trajectory(rng, 10)
    with pytest.raises(ValueError, match="window starts"):
        pc.planted_part(G, G, 4, [6])
    with pytest.raises(ValueError, match="dp"):
        pc.planted_part(G, G, 0, [0])
    with pytest.raises(ValueError, match="same frames"):
        pc.planted_part(G, G[:5], 1, [0])


# --------------------------------------------------------------------------- R^2
def test_planted_r2_is_one_for_a_perfect_prediction_and_at_most_zero_for_a_constant_or_shuffled_one(rng):
    planted = rng.standard_normal((300, 6)) * [0.01, 0.001, 0.001, 1e-4, 5e-3, 1e-4]
    for c in ("yaw", "rotation", "translation", "pose", [4], (0, 4)):
        assert pc.planted_r2(planted, planted, c) == pytest.approx(1.0)
        assert pc.planted_r2(np.tile(planted.mean(axis=0), (300, 1)), planted, c) == pytest.approx(0.0, abs=1e-12)
        for const in (np.zeros(6), 0.003 * np.ones(6), planted[0]):
            assert pc.planted_r2(np.tile(const, (300, 1)), planted, c) <= 1e-12
        assert pc.planted_r2(planted[rng.permutation(300)], planted, c) <= 0.0
    assert 0.5 < pc.planted_r2(planted + 0.3 * planted.std(axis=0) * rng.standard_normal((300, 6)), planted) < 1
    # scored on the chosen components only
    noisy = planted.copy()
    noisy[:, 0] += 1.0
    assert pc.planted_r2(noisy, planted, "yaw") == pytest.approx(1.0) and pc.planted_r2(noisy, planted, "pose") < 0


def test_planted_r2_rejects_bad_input(rng):
    y = rng.standard_normal((10, 6))
    with pytest.raises(ValueError, match="components"):
        pc.planted_r2(y, y, "heading")
    with pytest.raises(ValueError, match="components"):
        pc.planted_r2(y, y, [6])
    with pytest.raises(ValueError, match=r"\[n, 6\]"):
        pc.planted_r2(y[:, :3], y, "yaw")
    flat = y.copy()
    flat[:, 4] = 0.1
    with pytest.raises(ValueError, match="does not vary"):
        pc.planted_r2(y, flat, "yaw")


def test_the_plant_gain_is_the_share_of_the_plant_a_prediction_carries(rng):
    planted = np.zeros((400, 6))
    planted[:, 4] = 0.006 * rng.standard_normal(400)
    planted[:, 0] = 0.014 * rng.standard_normal(400)
    noise = 0.002 * rng.standard_normal((400, 6))
    for share in (1.0, 0.5, 0.0):
        g = pc.plant_gains(share * planted + noise + 0.01, planted)
        assert set(g) == set(pc.PLANT_AXES)
        assert all(abs(v - share) < 0.05 for v in g.values()), (share, g)
    assert all(abs(v) < 0.1 for v in pc.plant_gains(planted[rng.permutation(400)], planted).values())
    assert set(pc.plant_gains(planted, planted, [4])) == {4}
    part = pc.aligned({4: 0.5}, planted)
    np.testing.assert_array_equal(part[:, 4], 0.5 * planted[:, 4])
    assert not part[:, [0, 1, 2, 3, 5]].any()


# --------------------------------------------------------------------------- end to end
@pytest.mark.slow
def test_run_end_to_end_on_a_tiny_world(tiny_world, tmp_path, monkeypatch):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    monkeypatch.setenv("DPCLITE_DATA", str(tmp_path / "data"))
    out = tmp_path / "planted"
    res = pc.run(tiny_world, ["00"], "01", "02", 0.005, out=out, epochs=1, max_samples=16, scale="small")
    json.dumps(res)  # JSON-ready
    assert res["planted_root"] == str(out) and res["fold"] == {"train": ["00"], "val": "01", "test": ["02"]}
    assert res["dp"] == 4 and res["n_test_windows"] == len(res["scatter"]["planted_yaw"]) > 0
    assert set(res["correctors"]) == set(pc.DEFAULT_CORRECTORS)
    assert res["budget"]["epochs"] == 1 and res["budget"]["max_samples_per_epoch"] == 16
    for name, e in res["correctors"].items():
        assert set(e["r2"]) == set(pc.SCORED) and all(np.isfinite(v) for v in e["r2"].values()), name
        assert e["sees_images"] == (name in ("pose", "rotation", "yaw"))
        if e["sees_images"]:
            assert set(e["r2_shuffled"]) == set(pc.SCORED)
            assert len(res["scatter"][name]["shuffled_yaw"]) == res["n_test_windows"]
        else:
            assert e["r2_shuffled"] is None and res["scatter"][name]["shuffled_yaw"] is None
        assert set(e["segment"]) == {"window_ends", "full_rate"}
        assert set(e["segment"]["window_ends"]) == set(pc.SEGMENT_KEYS)
        assert e["trained"] and os.path.isfile(e["path"])
    for k in ("carrier_explains_plant", "carrier_corrector", "oracle", "best_constant"):
        assert set(res["ceiling"][k]) == set(pc.SCORED)
    assert res["ceiling"]["carrier_explains_plant"]["yaw"] > 0.95  # the carrier determines the planted yaw
    assert res["ceiling"]["best_constant"]["yaw"] <= 1e-9 + res["ceiling"]["oracle"]["yaw"]
    assert res["spread"]["max_abs_difference_from_planted_part"]["rotation"] < 1e-5  # first-order small
    assert set(res["segment"]["plant_adds"]) == {"window_ends", "full_rate"}
    assert res["seconds"]["total"] > 0 and len(res["load_average"]["before"]) == 3
    fig = pc.predicted_vs_planted_figure(res)
    assert len([a for a in fig.axes if a.has_data()]) == len(pc.DEFAULT_CORRECTORS)
    plt.close(fig)
    again = pc.run(tiny_world, ["00"], "01", "02", 0.005, out=out, epochs=1, max_samples=16, scale="small",
                   correctors=("constant", "yaw"))
    assert not again["correctors"]["yaw"]["trained"]  # the model cache, keyed on the planted copy
    assert again["correctors"]["yaw"]["r2"] == res["correctors"]["yaw"]["r2"]
    with pytest.raises(ValueError, match="different"):
        pc.run(tiny_world, ["00"], "00", "02", 0.005, out=out)
    with pytest.raises(ValueError, match="unknown corrector"):
        pc.run(tiny_world, ["00"], "01", "02", 0.005, out=out, correctors=("oracle",))


def _control_result(r2=0.95, shuffled=-0.9, removed=90.0, best_epoch=5, blind_r2=0.0):
    nets = {n: {"r2": {"yaw": r2}, "r2_shuffled": {"yaw": shuffled}, "best_epoch": best_epoch,
                "segment": {"window_ends": {"seg_trans_pct": removed, "seg_rot_millideg_per_m": removed}}}
            for n in pc.CONTROL_NETWORKS}
    blind = {n: {"r2": {"yaw": blind_r2}} for n in pc.CONTROL_BLIND}
    return {"correctors": {**nets, **blind}}


def test_failed_checks_names_each_broken_condition_and_nothing_else():
    assert pc.failed_checks(_control_result()) == []
    for kwargs, word in ((dict(r2=0.79), "R^2 0.790"), (dict(shuffled=0.2), "shuffled"), (dict(removed=49.0), "removed"),
                         (dict(best_epoch=0), "best epoch 0")):
        failed = pc.failed_checks(_control_result(**kwargs))
        assert len(failed) == len(pc.CONTROL_NETWORKS) and all(word in f for f in failed), failed
    assert pc.failed_checks(_control_result(removed=pc.MIN_REMOVED_PCT)) == []  # at least half: half holds
    failed = pc.failed_checks(_control_result(blind_r2=0.11))
    assert [f.split(":")[0] for f in failed] == list(pc.CONTROL_BLIND)
