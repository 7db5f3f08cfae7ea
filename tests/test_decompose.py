"""Tests of dpclite.evaluation.decompose (``python -m dpclite decompose``), against an independent
reference written here from the definitions alone: its own SE(3) exp/log (Barfoot's formulas), its
own chaining, its own least squares and its own KITTI-devkit segment errors, plain numpy.

The fixture: four drives of 1000 frames (about 1 km each) in KITTI layout. The VO of drives 00-02 is
the truth with a steady per-frame bias in front, ``That_k = exp(d^) S(T_k) exp(n_k^)`` (a roll of
d = +2.4e-4 rad about the camera's z axis, S a 1 % too long translation, n_k small noise); drive 02
also has two gross failures; drive 03 is exact but for one gross failure.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dpclite.__main__ import main as cli_main

N_FRAMES = 1000
ROLL = 2.4e-4      # rad per frame, about the camera's z (forward) axis, planted on the left
SCALE = 1.01       # the VO's translations are 1 % too long
LENGTHS = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)
STEP = 10          # the KITTI devkit's: a segment starts every 10 frames


# --------------------------------------------------------------------------- the reference (plain numpy)
def ref_hat(v):
    """``v^`` for ``[..., 3]``."""
    x, y, z = v[..., 0], v[..., 1], v[..., 2]
    o = np.zeros_like(x)
    return np.stack([np.stack([o, -z, y], -1), np.stack([z, o, -x], -1), np.stack([-y, x, o], -1)], -2)


def ref_so3_exp_and_J(phi):
    """Barfoot (7.3x): C = cos t I + (1 - cos t) a a^T + sin t a^, J = sin t/t I + (1 - sin t/t) a a^T
    + (1 - cos t)/t a^; their Taylor series below 1e-6 rad."""
    phi = np.asarray(phi, float)
    t = np.linalg.norm(phi, axis=-1)[..., None, None]
    I = np.broadcast_to(np.eye(3), phi.shape[:-1] + (3, 3))
    small = t < 1e-6
    ts = np.where(small, 1.0, t)
    a = phi[..., :, None] / ts
    aaT, ah = a @ np.swapaxes(a, -1, -2), ref_hat(phi) / ts
    C = np.cos(ts) * I + (1 - np.cos(ts)) * aaT + np.sin(ts) * ah
    J = np.sin(ts) / ts * I + (1 - np.sin(ts) / ts) * aaT + (1 - np.cos(ts)) / ts * ah
    P = ref_hat(phi)
    C = np.where(small, I + P + 0.5 * P @ P, C)
    J = np.where(small, I + 0.5 * P + P @ P / 6.0, J)
    return C, J


def ref_se3_exp(xi):
    """``exp(xi^) = [[C, J rho], [0, 1]]`` for ``[..., 6]``, xi = [rho; phi]."""
    xi = np.asarray(xi, float)
    C, J = ref_so3_exp_and_J(xi[..., 3:])
    T = np.zeros(xi.shape[:-1] + (4, 4))
    T[..., :3, :3] = C
    T[..., :3, 3] = (J @ xi[..., :3, None])[..., 0]
    T[..., 3, 3] = 1.0
    return T


def ref_se3_log(T):
    """``[J^-1 t; phi]`` with the angle from atan2(|skew|, (tr - 1)/2) (below pi) and J^-1 t by a solve."""
    T = np.asarray(T, float)
    C = T[..., :3, :3]
    S = 0.5 * (C - np.swapaxes(C, -1, -2))
    s = np.stack([S[..., 2, 1], S[..., 0, 2], S[..., 1, 0]], -1)
    sin = np.linalg.norm(s, axis=-1)
    cos = 0.5 * (np.trace(C, axis1=-2, axis2=-1) - 1.0)
    t = np.arctan2(sin, cos)
    scale = np.where(sin > 1e-12, t / np.where(sin > 1e-12, sin, 1.0), 1.0)
    phi = s * scale[..., None]
    _, J = ref_so3_exp_and_J(phi)
    rho = np.linalg.solve(J, T[..., :3, 3:4])[..., 0]
    return np.concatenate([rho, phi], -1)


def ref_chain(first, windows, vo, dp):
    """Window j (frames j dp .. (j + 1) dp) chained from ``first``; frames inside a window and after
    the last one follow the VO, frame by frame."""
    n = len(vo)
    out = [None] * n
    out[0] = first
    n_win = len(windows)
    for f in range(1, n):
        j, r = divmod(f, dp)
        if r == 0 and j <= n_win:
            out[f] = out[f - dp] @ windows[j - 1]
        else:
            out[f] = out[f - 1] @ np.linalg.inv(vo[f - 1]) @ vo[f]
    return np.stack(out)


def ref_segment_errors(est, gt):
    """The KITTI devkit's ``calcSequenceErrors`` (a segment every 10 frames, ending at the first frame
    farther than L along the ground truth): the mean over lengths of the per-length means of
    |t(E)| / L (%) and angle(E) / L (millideg/m), ``E = (P_f^-1 P_l)^-1 (G_f^-1 G_l)``."""
    steps = np.linalg.norm(np.diff(gt[:, :3, 3], axis=0), axis=1)
    dist = np.concatenate([[0.0], np.cumsum(steps)])
    per = {L: ([], []) for L in LENGTHS}
    for f in range(0, len(gt), STEP):
        for L in LENGTHS:
            beyond = np.nonzero(dist > dist[f] + L)[0]
            if not beyond.size:
                continue
            last = beyond[0]
            E = np.linalg.inv(np.linalg.inv(est[f]) @ est[last]) @ (np.linalg.inv(gt[f]) @ gt[last])
            # the devkit takes acos of the trace, which reads ~1e-8 rad for an exact segment; atan2 does not
            S = E[:3, :3] - E[:3, :3].T
            angle = math.atan2(0.5 * math.sqrt(S[2, 1] ** 2 + S[0, 2] ** 2 + S[1, 0] ** 2),
                               0.5 * (np.trace(E[:3, :3]) - 1.0))
            per[L][0].append(np.linalg.norm(E[:3, 3]) / L)
            per[L][1].append(angle / L)
    filled = [v for v in per.values() if v[0]]
    return (100.0 * np.mean([np.mean(v[0]) for v in filled]),
            1000.0 * np.degrees(np.mean([np.mean(v[1]) for v in filled])))


def ref_decompose(drives, dp=1, fraction=0.01):
    """Per drive: the raw segment errors and the shares (%) the leave-one-out constant, the leave-one-out
    linear correction and the repair of the worst ceil(1 %) remove, plus the mean error and the constant."""
    mot = {}
    for d, (G, P) in drives.items():
        T = np.linalg.inv(G[:-dp]) @ G[dp:]
        Th = np.linalg.inv(P[:-dp]) @ P[dp:]
        mot[d] = (T, Th, ref_se3_log(T @ np.linalg.inv(Th)), ref_se3_log(Th))
    out = {}
    for d, (G, P) in drives.items():
        T, Th, e, xh = mot[d]
        E = np.concatenate([mot[o][2] for o in drives if o != d])
        X = np.concatenate([np.hstack([mot[o][3], np.ones((len(mot[o][3]), 1))]) for o in drives if o != d])
        c = E.mean(axis=0)
        W = np.linalg.lstsq(X, E, rcond=None)[0]
        w = np.arange(0, len(G) - dp, dp)
        Tw, Thw, ew, xw = T[w], Th[w], e[w], xh[w]
        k = max(1, math.ceil(fraction * len(w) - 1e-9))
        worst = np.argsort(-np.linalg.norm(ew, axis=1), kind="stable")[:k]
        rep = Thw.copy()
        rep[worst] = Tw[worst]
        variants = {"raw": Thw, "constant": ref_se3_exp(c) @ Thw,
                    "linear": ref_se3_exp(np.hstack([xw, np.ones((len(w), 1))]) @ W) @ Thw, "repaired": rep}
        seg = {name: ref_segment_errors(ref_chain(G[0], v, P, dp), G) for name, v in variants.items()}
        raw = seg["raw"]
        out[d] = {"raw": raw, "mean_error": e.mean(axis=0), "c": c, "W": W, "n_repaired": k,
                  **{name: [100.0 * (raw[j] - seg[name][j]) / raw[j] for j in (0, 1)]
                     for name in ("constant", "linear", "repaired")}}
    return out


# --------------------------------------------------------------------------- the fixture
def smooth_drive(rng, n):
    """Ground truth ``[n, 4, 4]``: forward (camera z) at 0.5-1.5 m per frame, varying slowly, turning
    (yaw about the camera's y axis) up to ~0.02 rad per frame, a little pitch."""
    k = np.arange(n - 1)
    speed = 1.0 + 0.5 * np.sin(2 * np.pi * k / rng.uniform(300, 500) + rng.uniform(0, 2 * np.pi))
    yaw = sum(rng.uniform(0.004, 0.01) * np.sin(2 * np.pi * k / rng.uniform(80, 300) + rng.uniform(0, 2 * np.pi))
              for _ in range(3))
    xi = np.zeros((n - 1, 6))
    xi[:, 2] = speed
    xi[:, 4] = yaw
    xi[:, 3] = 1e-4 * np.sin(2 * np.pi * k / 150)
    rel = ref_se3_exp(xi)
    poses = [np.eye(4)]
    for M in rel:
        poses.append(poses[-1] @ M)
    return np.stack(poses)


def corrupt(rng, gt, bias: bool, failures=(), noise=(0.003, 2e-5)):
    """A VO of ``gt``: every motion ``exp(d^) S(T_k) exp(n_k^)`` (with ``bias``; else ``exp(n_k^) T_k``),
    and at each frame of ``failures`` a gross error (0.5 m sideways, 0.01 rad of yaw) in front."""
    rel = [np.linalg.inv(a) @ b for a, b in zip(gt[:-1], gt[1:])]
    d = ref_se3_exp(np.array([0, 0, 0, 0, 0, ROLL]))
    fail = ref_se3_exp(np.array([0.5, 0, 0, 0, 0.01, 0]))
    poses = [np.eye(4)]
    for k, T in enumerate(rel):
        n = np.concatenate([noise[0] * rng.standard_normal(3), noise[1] * rng.standard_normal(3)])
        M = T.copy()
        if bias:
            M[:3, 3] *= SCALE
            M = d @ M
        M = M @ ref_se3_exp(n)
        if k in failures:
            M = fail @ M
        poses.append(poses[-1] @ M)
    return np.stack(poses)


def write_kitti_poses(path: Path, poses):
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(path, np.asarray(poses)[:, :3, :].reshape(len(poses), 12), fmt="%.12e")


def write_root(root: Path, gts: dict, vos: dict, vo_dir: Path):
    for seq, gt in gts.items():
        folder = root / "sequences" / seq
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "times.txt").write_text("".join(f"{0.1 * i:.6e}\n" for i in range(len(gt))))
        write_kitti_poses(root / "poses" / f"{seq}.txt", gt)
    for seq, vo in vos.items():
        write_kitti_poses(vo_dir / f"{seq}.txt", vo)


@pytest.fixture(scope="module")
def world(tmp_path_factory):
    """Four ~1 km drives in KITTI layout and their VO files; returns (root, vo_dir, {id: (G, P)} as read back)."""
    rng = np.random.default_rng(2018)
    base = tmp_path_factory.mktemp("decompose")
    root, vo_dir = base / "root", base / "vo"
    gts = {s: smooth_drive(rng, N_FRAMES) for s in ("00", "01", "02", "03")}
    vos = {"00": corrupt(rng, gts["00"], True), "01": corrupt(rng, gts["01"], True),
           "02": corrupt(rng, gts["02"], True, failures=(300, 650)),
           "03": corrupt(rng, gts["03"], False, failures=(500,), noise=(1e-6, 1e-8))}
    write_root(root, gts, vos, vo_dir)
    read = {s: (np.loadtxt(root / "poses" / f"{s}.txt").reshape(-1, 3, 4), np.loadtxt(vo_dir / f"{s}.txt").reshape(-1, 3, 4))
            for s in gts}
    bottom = np.array([[[0, 0, 0, 1.0]]])
    drives = {s: tuple(np.concatenate([a, np.repeat(bottom, len(a), 0)], axis=1) for a in pair) for s, pair in read.items()}
    return root, vo_dir, drives


@pytest.fixture(scope="module")
def result(world):
    from dpclite.evaluation.decompose import decompose, drives_from_files

    root, vo_dir, _ = world
    return decompose(drives_from_files(root, vo_dir), dp=1)


@pytest.fixture(scope="module")
def reference(world):
    return ref_decompose(world[2], dp=1)


# --------------------------------------------------------------------------- tests
def test_the_fixture_is_long_enough_for_every_segment_length(world):
    for G, _ in world[2].values():
        assert np.linalg.norm(np.diff(G[:, :3, 3], axis=0), axis=1).sum() > 850.0


def test_the_reference_lie_functions_invert_each_other(rng):
    xi = rng.normal(size=(50, 6)) * [1, 1, 1, 0.5, 0.5, 0.5]
    assert np.allclose(ref_se3_log(ref_se3_exp(xi)), xi, atol=1e-10)
    from dpclite.geometry.lie import se3_exp
    assert np.allclose(ref_se3_exp(xi), se3_exp(xi), atol=1e-12)


def test_shares_agree_with_the_independent_reference(result, reference):
    for d, ref in reference.items():
        got = result["drives"][d]
        assert got["n_repaired"] == ref["n_repaired"] == 10  # ceil(1 % of 999 motions)
        assert np.allclose([got["raw_seg_trans_pct"], got["raw_seg_rot_millideg_per_m"]], ref["raw"], rtol=1e-6)
        for key, name in (("constant_removed_pct", "constant"), ("linear_removed_pct", "linear"),
                          ("repair_removed_pct", "repaired")):
            # the brief asks for 1 percentage point; they agree to ~3e-8 (rounding)
            assert np.allclose(got[key], ref[name], atol=1e-6), (d, key, got[key], ref[name])
        assert np.allclose(got["mean_error"], ref["mean_error"], atol=1e-12)
        assert np.allclose(got["constant"], ref["c"], atol=1e-12)
        assert np.allclose(got["linear_coefficients"], ref["W"], atol=1e-9)


def test_shares_agree_with_the_reference_at_dp_2(world):
    from dpclite.evaluation.decompose import decompose

    drives = {s: world[2][s] for s in ("00", "01", "03")}
    got, ref = decompose(drives, dp=2), ref_decompose(drives, dp=2)
    for d in drives:
        v = got["drives"][d]
        assert v["n_motions"] == N_FRAMES - 2 and v["n_windows"] == (N_FRAMES - 1) // 2
        assert np.allclose([v["raw_seg_trans_pct"], v["raw_seg_rot_millideg_per_m"]], ref[d]["raw"], rtol=1e-6)
        for key, name in (("constant_removed_pct", "constant"), ("linear_removed_pct", "linear"),
                          ("repair_removed_pct", "repaired")):
            assert np.allclose(v[key], ref[d][name], atol=1e-6), (d, key)


def test_the_constant_recovers_the_planted_bias(world, result):
    from dpclite.evaluation.decompose import fit_constant, frame_errors

    # Sign: That = exp(d^) S(T) exp(n^), so T That^-1 = T exp(-n^) S(T)^-1 exp(-d^), whose rotation is
    # exp(-d^) up to the noise: e_k's phi_z is -ROLL, not +ROLL. And S(T)^-1 leaves the translation
    # -0.01 t (T S(T)^-1 = [I, t - 1.01 t]): rho_z is about -1 % of the forward step.
    for d in ("00", "01", "02"):
        assert result["drives"][d]["mean_error"][5] == pytest.approx(-ROLL, abs=2e-6)
        assert result["drives"][d]["median_error"][5] == pytest.approx(-ROLL, abs=2e-6)
    assert abs(result["drives"]["03"]["median_error"][5]) < 1e-7
    c = fit_constant([frame_errors(*world[2][d]).e for d in ("00", "01")])
    assert c[5] == pytest.approx(-ROLL, rel=0.01)
    assert c[2] == pytest.approx(-0.01 / SCALE * 1.0, rel=0.05)  # mean speed ~1 m per frame
    assert np.all(np.abs(c[[0, 1, 3, 4]]) < 1e-4)


def test_the_constant_removes_most_of_a_biased_drives_error(world):
    from dpclite.evaluation.decompose import decompose

    biased = decompose({d: world[2][d] for d in ("00", "01", "02")})
    for d in ("00", "01"):
        v = biased["drives"][d]
        assert v["raw_seg_trans_pct"] > 0.5 and v["raw_seg_rot_millideg_per_m"] > 5.0
        t, r = v["constant_removed_pct"]
        assert t > 60 and r > 90, (d, t, r)
    m = biased["mean"]
    assert m["constant_removed_pct"][1] > 80


def test_repairing_the_worst_motions_removes_a_single_failure_and_not_a_bias(result):
    t, r = result["drives"]["03"]["repair_removed_pct"]
    assert t > 95 and r > 95, (t, r)
    assert 500 in result["drives"]["03"]["repaired_windows"]  # the failure is motion 500 -> 501
    for d in ("00", "01"):
        t, r = result["drives"][d]["repair_removed_pct"]
        assert abs(t) < 10 and abs(r) < 10, (d, t, r)
    assert {300, 650} <= set(result["drives"]["02"]["repaired_windows"])


def test_the_linear_correction_recovers_a_planted_scale_error(world, result):
    from dpclite.evaluation.decompose import fit_linear, frame_errors, predict_linear

    mot = [frame_errors(*world[2][d]) for d in ("00", "01")]
    W = fit_linear([m.e for m in mot], [m.xi_hat for m in mot])
    assert W.shape == (7, 6)
    # e_rho = -0.01 t = -(0.01 / 1.01) t_hat: the coefficient of rho_hat_z on e_rho_z
    assert W[2, 2] == pytest.approx(-0.01 / SCALE, abs=2e-4)
    fit = predict_linear(W, mot[0].xi_hat)
    # the roll: the true motions have phi_z = 0, so e_phi_z = -phi_hat_z (W[5, 5] = -1) fits it exactly
    assert fit[:, 5].mean() == pytest.approx(-ROLL, rel=0.01)
    assert np.abs(fit[:, 2] - mot[0].e[:, 2]).max() < 0.02
    # the speed varies, so a scale error is not a constant: the linear fit removes more translation error
    for d in ("00", "01"):
        v = result["drives"][d]
        assert v["linear_removed_pct"][0] > v["constant_removed_pct"][0] + 5, d
        assert v["linear_removed_pct"][0] > 80


def test_summary_is_the_mean_over_drives(result):
    m, drives = result["mean"], result["drives"].values()
    assert m["n_drives"] == 4 and m["n_motions"] == 4 * (N_FRAMES - 1)
    assert m["raw_seg_trans_pct"] == pytest.approx(np.mean([v["raw_seg_trans_pct"] for v in drives]))
    assert m["repair_removed_pct"][1] == pytest.approx(np.mean([v["repair_removed_pct"][1] for v in drives]))
    lo, hi = m["raw_seg_trans_pct_range"]
    assert lo == min(v["raw_seg_trans_pct"] for v in drives) and hi == max(v["raw_seg_trans_pct"] for v in drives)
    assert m["mean_error"][5] == pytest.approx(np.mean([v["mean_error"][5] for v in drives]))  # equal counts


def test_the_command_prints_the_table_and_writes_the_json(world, result, tmp_path, capsys):
    root, vo_dir, _ = world
    out = tmp_path / "d" / "decompose.json"
    assert cli_main(["decompose", "--data", str(root), "--vo", str(vo_dir), "--json", str(out)]) == 0
    text = capsys.readouterr().out
    print(text)
    lines = text.splitlines()
    assert any(line.startswith("mean ") for line in lines)
    for d in ("00", "01", "02", "03"):
        assert any(line.startswith(f"{d} ") for line in lines)
    assert "phi_z" in text and "rho in mm" in text
    doc = json.loads(out.read_text())
    assert doc["vo"] == str(vo_dir) and doc["dp"] == 1 and doc["seg_step"] == 10 and doc["repair_rounding"] == "ceil"
    assert set(doc["drives"]) == {"00", "01", "02", "03"}
    keys = {"raw_seg_trans_pct", "raw_seg_rot_millideg_per_m", "constant_removed_pct", "linear_removed_pct",
            "repair_removed_pct", "mean_error", "median_error", "n_motions", "segment_errors", "constant"}
    assert keys <= set(doc["drives"]["00"])
    assert {"raw_seg_trans_pct", "raw_seg_rot_millideg_per_m", "constant_removed_pct", "linear_removed_pct",
            "repair_removed_pct", "raw_seg_trans_pct_range", "mean_error"} <= set(doc["mean"])
    assert np.allclose(doc["drives"]["02"]["linear_removed_pct"], result["drives"]["02"]["linear_removed_pct"])


def test_without_vo_the_course_svo_runs_of_every_sequence_with_ground_truth(tmp_path, kitti_fake, monkeypatch, capsys):
    from dpclite.odometry import vo as vo_module

    rng = np.random.default_rng(3)
    root = tmp_path / "k"
    kitti_fake.make_dataset(root, rng, "00", n=5, colour_n=None)               # poses list 9 frames, images 5
    kitti_fake.make_dataset(root, rng, "01", n=6, colour_n=None, n_listed=6)
    kitti_fake.make_dataset(root, rng, "02", n=5, colour_n=None, poses=False)  # no ground truth: not a drive
    calls = []

    class Run:
        def __init__(self, poses):
            self.poses = poses

    def fake_run_vo(seq, frames, camera, cache=False, progress=False):
        calls.append((seq.seq_id, tuple(frames), camera, cache))
        gt = seq.poses[frames[0]:frames[1]]
        return Run(np.linalg.inv(gt[0]) @ gt @ ref_se3_exp(np.array([0.01, 0, 0, 0, 0, 1e-3])))

    monkeypatch.setattr(vo_module, "prefetch_vo", lambda items, camera="gray", progress=False: None)
    monkeypatch.setattr(vo_module, "run_vo", fake_run_vo)
    out = tmp_path / "o.json"
    assert cli_main(["decompose", "--data", str(root), "--json", str(out)]) == 0
    assert calls == [("00", (0, 5), "gray", True), ("01", (0, 6), "gray", True)]
    doc = json.loads(out.read_text())
    assert doc["vo"] == "S-VO" and list(doc["drives"]) == ["00", "01"]
    assert doc["drives"]["00"]["n_motions"] == 4 and doc["drives"]["00"]["raw_seg_trans_pct"] is None  # no segment
    assert "no segment" in capsys.readouterr().out


def test_the_module_does_not_import_torch():
    code = "import sys, dpclite.evaluation.decompose; print('torch' in sys.modules)"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.strip() == "False"


# --------------------------------------------------------------------------- bad input
@pytest.fixture
def small(tmp_path):
    """Two 30-frame drives in KITTI layout with VO files: a root for the bad-input tests."""
    rng = np.random.default_rng(5)
    root, vo_dir = tmp_path / "root", tmp_path / "vo"
    gts = {s: smooth_drive(rng, 30) for s in ("00", "01")}
    write_root(root, gts, {s: corrupt(rng, g, True) for s, g in gts.items()}, vo_dir)
    return root, vo_dir


def _one_line_error(capsys, argv, *needles):
    assert cli_main(argv) == 2
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert "\n" not in err and err.startswith("dpclite decompose: error:"), captured.err
    for needle in needles:
        assert needle in err, (needle, err)
    return err


def test_the_small_root_is_valid(small, capsys):
    root, vo_dir = small
    assert cli_main(["decompose", "--data", str(root), "--vo", str(vo_dir)]) == 0
    assert "no segment" in capsys.readouterr().out


def test_a_missing_root_or_folder_is_one_line(small, tmp_path, capsys):
    root, vo_dir = small
    _one_line_error(capsys, ["decompose", "--data", str(tmp_path / "nowhere"), "--vo", str(vo_dir)],
                    "nowhere", "missing dataset root")
    bare = tmp_path / "bare"
    (bare / "poses").mkdir(parents=True)
    _one_line_error(capsys, ["decompose", "--data", str(bare), "--vo", str(vo_dir)], str(bare / "sequences"), "missing")
    (bare / "poses").rmdir()
    (bare / "sequences").mkdir()
    _one_line_error(capsys, ["decompose", "--data", str(bare), "--vo", str(vo_dir)], str(bare / "poses"), "missing")
    _one_line_error(capsys, ["decompose", "--data", str(root), "--vo", str(tmp_path / "novo")], "novo", "missing --vo")


def test_a_vo_file_with_the_wrong_number_of_lines_is_one_line(small, capsys):
    root, vo_dir = small
    lines = (vo_dir / "01.txt").read_text().splitlines()
    (vo_dir / "01.txt").write_text("\n".join(lines[:-3]) + "\n")
    _one_line_error(capsys, ["decompose", "--data", str(root), "--vo", str(vo_dir)],
                    str(vo_dir / "01.txt"), "27 poses", "has 30")


def test_a_vo_line_without_12_numbers_is_one_line(small, capsys):
    root, vo_dir = small
    lines = (vo_dir / "01.txt").read_text().splitlines()
    lines[2] = " ".join(lines[2].split()[:11])
    (vo_dir / "01.txt").write_text("\n".join(lines) + "\n")
    _one_line_error(capsys, ["decompose", "--data", str(root), "--vo", str(vo_dir)],
                    str(vo_dir / "01.txt"), "line 3", "expected 12 numbers", "got 11")
    lines[2] = " ".join(["x"] * 12)
    (vo_dir / "01.txt").write_text("\n".join(lines) + "\n")
    _one_line_error(capsys, ["decompose", "--data", str(root), "--vo", str(vo_dir)], "line 3", "not a list of numbers")


def test_a_bad_dp_is_one_line(small, capsys):
    root, vo_dir = small
    _one_line_error(capsys, ["decompose", "--data", str(root), "--vo", str(vo_dir), "--dp", "0"], "--dp", ">= 1")
    _one_line_error(capsys, ["decompose", "--data", str(root), "--vo", str(vo_dir), "--dp", "40"], "drive 00", "dp 40")


def test_fewer_than_two_drives_is_one_line(small, capsys):
    root, vo_dir = small
    (vo_dir / "01.txt").rename(vo_dir / "07.txt")  # no ground truth for 07: not a drive
    _one_line_error(capsys, ["decompose", "--data", str(root), "--vo", str(vo_dir)], str(vo_dir), "1 drive(s)", "00",
                    "at least 2")


def test_the_functions_check_their_input(world):
    from dpclite.evaluation.decompose import decompose, frame_errors, n_repaired

    G, P = world[2]["00"]
    with pytest.raises(ValueError, match="at least 2"):
        decompose({"00": (G, P)})
    with pytest.raises(ValueError, match="positive integer"):
        frame_errors(G, P, 0)
    with pytest.raises(ValueError, match="999 poses"):
        frame_errors(G, P[:-1])
    assert [n_repaired(n) for n in (1, 99, 100, 101, 999, 1000)] == [1, 1, 1, 2, 10, 10]
    assert n_repaired(50, 0.0) == 0

