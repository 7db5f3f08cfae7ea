"""Correction targets (eq. 1), blind correctors, DPC-Net (figure 2), training and correction."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from dpclite.geometry.lie import se3_exp
from dpclite.geometry.trajectory import poses_from_relative
from dpclite.learning.baselines import ConstantCorrector, LinearCorrector
from dpclite.learning.dataset import SequenceData
from dpclite.learning.dpcnet import DPCNet, n_parameters
from dpclite.learning.targets import correction_samples, window_starts
from dpclite.learning.train import TrainConfig, TrainingError, load_checkpoint, train_network


def _drive(rng, m, bias=1.03, noise=0.0):
    """Ground truth (1 m/frame forward, gentle turns) and a VO whose steps are ``bias`` too long."""
    steps = se3_exp(np.column_stack([rng.normal(0, 0.01, m - 1), rng.normal(0, 0.01, m - 1), np.ones(m - 1),
                                     rng.normal(0, 0.002, (m - 1, 2)), rng.normal(0, 0.02, m - 1)]))
    gt = poses_from_relative(steps)
    vo_steps = steps.copy()
    vo_steps[:, :3, 3] *= bias
    if noise:
        vo_steps = se3_exp(rng.normal(0, noise, (m - 1, 6))) @ vo_steps
    return gt, poses_from_relative(vo_steps)


def test_window_starts_all_and_nonoverlapping():
    np.testing.assert_array_equal(window_starts(10, 4, "all"), np.arange(6))
    np.testing.assert_array_equal(window_starts(10, 4, "nonoverlapping"), [0, 4])
    np.testing.assert_array_equal(window_starts(9, 4, "nonoverlapping"), [0, 4])
    assert window_starts(3, 4).size == 0
    with pytest.raises(ValueError, match="dp"):
        window_starts(10, 0)


def test_targets_satisfy_eqs_1_and_4(rng):
    gt, vo = _drive(rng, 30, noise=0.01)
    s = correction_samples(gt, vo, dps=(3, 4, 5), windows="all")
    assert len(s) == (30 - 3) + (30 - 4) + (30 - 5)
    np.testing.assert_allclose(se3_exp(s.xi_target) @ s.T_vo, s.T_true, atol=1e-10)  # eq. 4
    i, dp = int(s.start[40]), int(s.dp[40])
    np.testing.assert_allclose(s.T_true[40], np.linalg.inv(gt[i]) @ gt[i + dp], atol=1e-12)
    with pytest.raises(ValueError, match="need at least"):
        correction_samples(gt[:4], vo[:4], dps=(4,), seq_id="07")


@pytest.mark.kitti
@pytest.mark.slow
def test_targets_on_real_excerpt_pairs(kitti_excerpt):
    from dpclite.datasets.kitti import Sequence
    from dpclite.geometry.trajectory import select_frames
    from dpclite.odometry.vo import run_vo

    seq = Sequence(kitti_excerpt, "06")
    res = run_vo(seq, (0, 21), "gray", cache=True)
    gt = select_frames(seq.poses, 0, 21)
    s = correction_samples(gt, res.poses, dps=(4,), windows="nonoverlapping")
    assert len(s) == 5
    np.testing.assert_allclose(se3_exp(s.xi_target) @ s.T_vo, s.T_true, atol=1e-9)
    # the VO is good to about a percent: the corrections are small
    assert np.abs(s.xi_target[:, :3]).max() < 0.2 and np.abs(s.xi_target[:, 3:]).max() < 0.01


def test_blind_correctors_recover_what_they_can_see(rng):
    gt, vo = _drive(rng, 200, bias=1.05)
    s = correction_samples(gt, vo, dps=(4,), windows="all")
    const = ConstantCorrector().fit(s)
    np.testing.assert_allclose(const.predict(s.xi_vo[:3]), np.tile(s.xi_target.mean(0), (3, 1)))
    lin = LinearCorrector().fit(s)
    # the target of a pure scale bias is linear in the VO's own estimate: linear removes nearly all of it
    resid = np.abs(lin.predict(s.xi_vo) - s.xi_target).mean()
    assert resid < 0.05 * np.abs(s.xi_target - s.xi_target.mean(0)).mean()
    again = LinearCorrector.from_state(lin.state())
    np.testing.assert_array_equal(again.predict(s.xi_vo), lin.predict(s.xi_vo))
    with pytest.raises(ValueError, match="need >= 7"):
        LinearCorrector().fit(s.subset(slice(0, 5)))


@pytest.mark.parametrize("target, dim", [("pose", 6), ("rotation", 3), ("yaw", 1)])
def test_small_dpcnet_shapes_and_starts_at_the_identity(target, dim):
    torch.manual_seed(0)
    net = DPCNet("small", in_channels=6 if target == "pose" else 3, target=target)
    assert n_parameters(net) <= 1_000_000
    x = torch.randn(3, 2, net.in_channels, *net.input_size)
    out = net(x)
    assert out.shape == (3, dim) and torch.equal(out, torch.zeros(3, dim))
    with pytest.raises(ValueError, match="expects images"):
        net(torch.randn(3, 2, net.in_channels, 40, 160))
    res = DPCNet("small", 6, "pose", residual_dim=6)
    assert torch.equal(res(torch.randn(3, 2, 6, *res.input_size), torch.randn(3, 6)), torch.zeros(3, 6))


@pytest.mark.slow
def test_paper_dpcnet_has_the_authors_layers():
    net = DPCNet("paper", in_channels=6, target="pose")
    assert abs(n_parameters(net) - 196e6) < 1e6  # about 196 M parameters
    assert net.feature_shape == (6, 1, 2)  # a final 1x2 convolution on a 120x400 input
    with torch.no_grad():
        out = net(torch.randn(1, 2, 6, 120, 400))
    assert out.shape == (1, 6) and torch.equal(out, torch.zeros(1, 6))


@pytest.mark.parametrize("preset", ["small", "paper"])
@pytest.mark.parametrize("target, dim", [("pose", 6), ("rotation", 3), ("yaw", 1)])
def test_the_last_3x3_block_keeps_six_channels_and_only_the_final_convolution_narrows(preset, target, dim):
    """As the authors' network (utiasSTARS/dpc-net, net.py): the trunk's last 3x3 block has 6 channels for
    every target; only the final convolution maps to the output's size. One channel there would let
    Dropout2d silence the whole yaw signal in a tenth of the steps."""
    with torch.device("meta"):  # the paper's network (about 196 M parameters) without allocating it
        net = DPCNet(preset, in_channels=6 if target == "pose" else 3, target=target)
    convs = [m for m in net.trunk.modules() if isinstance(m, torch.nn.Conv2d)]
    assert convs[-1].kernel_size == (3, 3) and convs[-1].out_channels == max(6, dim)
    assert all(c.out_channels >= 6 for c in convs)
    assert net.final.in_channels == convs[-1].out_channels and net.final.out_channels == dim
    assert net.feature_shape[0] == max(6, dim)
    drop = [m for m in net.trunk[-1] if isinstance(m, torch.nn.Dropout2d)]
    assert len(drop) == 1  # dropout after the last 3x3 block, over its 6 channels


def test_the_module_docstring_matches_the_layers():
    """The final convolution of each preset covers what its input leaves (small 32 x 96: 1 x 2 cells, like the
    paper's 120 x 400), and the paper preset's parameter count in the docstring is the course's count."""
    import re

    from dpclite.learning import dpcnet

    doc = " ".join(dpcnet.__doc__.split())
    for preset in ("small", "paper"):
        for target in ("pose", "rotation", "yaw"):
            with torch.device("meta"):
                net = DPCNet(preset, in_channels=6 if target == "pose" else 3, target=target)
            assert net.final.kernel_size == (1, 2) == net.feature_shape[1:], (preset, target)
    small_claim = doc[doc.index("``small``"):]
    assert "1 x 3" not in doc and "covers 1 x 2 cells" in small_claim, small_claim[:400]
    with torch.device("meta"):
        paper = DPCNet("paper", in_channels=6, target="pose")
    stated = float(re.search(r"about ([0-9.]+) M parameters", doc).group(1))
    assert abs(stated - n_parameters(paper) / 1e6) < 0.05, (stated, n_parameters(paper))


def test_a_network_with_the_old_narrow_last_block_is_refused_with_a_clear_message():
    from dpclite.learning.dpcnet import ARCHITECTURE_VERSION, from_config

    assert ARCHITECTURE_VERSION >= 2
    for target in ("rotation", "yaw"):
        config = DPCNet("small", 3, target).config()
        assert config["version"] == ARCHITECTURE_VERSION
        assert from_config(config).config() == config
        old = {k: v for k, v in config.items() if k != "version"}  # written before the version existed
        with pytest.raises(ValueError, match="retrain"):
            from_config(old)
    # the pose network and the residual head did not change: their old checkpoints still load
    for net in (DPCNet("small", 6, "pose"), DPCNet("small", 6, "yaw", residual_dim=6)):
        old = {k: v for k, v in net.config().items() if k != "version"}
        assert from_config(old).config() == net.config()


def _fake_data(rng, seq_id, m=60, bias=1.03):
    gt, vo = _drive(rng, m, bias=bias, noise=0.002)
    frames = rng.integers(0, 256, (m, 2, *DPCNet("small").input_size, 3), dtype=np.uint8)
    return SequenceData(seq_id, gt, vo, frames)


def _config(**kw):
    base = dict(model="dpcnet", epochs=2, batch_size=16, dps=(3, 4, 5), camera="colour", seed=3)
    base.update(kw)
    return TrainConfig(**base)


@pytest.mark.slow
def test_training_keeps_the_best_epoch_and_beats_the_identity(rng, tmp_path):
    torch.set_num_threads(2)
    train = [_fake_data(rng, "00"), _fake_data(rng, "01")]
    val = [_fake_data(rng, "02")]
    out = tmp_path / "m.pt"
    payload = train_network(train, val, _config(epochs=3, lr=3e-3), out=out, progress=lambda m: None)
    hist = payload["history"]
    assert [h["epoch"] for h in hist] == [0, 1, 2, 3]
    assert payload["best_val_loss"] == min(h["val_loss"] for h in hist)
    # a constant 3 % scale bias is learnable from the biases alone: better than the identity
    assert payload["best_val_loss"] < 0.5 * hist[0]["val_loss"]
    saved = load_checkpoint(out)
    assert saved["best_epoch"] == payload["best_epoch"] and np.asarray(saved["covariance"]).shape == (6, 6)
    for key in ("state", "net_config", "normalisation", "data_fingerprint", "epoch", "camera", "size"):
        assert key in saved


@pytest.mark.slow
def test_same_seed_same_model_and_resume_continues(rng, tmp_path):
    torch.set_num_threads(2)
    train = [_fake_data(rng, "00", m=40)]
    val = [_fake_data(rng, "01", m=30)]
    a = train_network(train, val, _config(epochs=2), out=tmp_path / "a.pt", progress=lambda m: None)
    b = train_network(train, val, _config(epochs=2), out=tmp_path / "b.pt", progress=lambda m: None)
    for k in a["state"]:
        assert torch.equal(a["state"][k], b["state"][k]), k
    # an interrupted run (1 epoch) resumed to 2 epochs gives the uninterrupted history
    train_network(train, val, _config(epochs=1), out=tmp_path / "c.pt", progress=lambda m: None)
    c = train_network(train, val, _config(epochs=2), out=tmp_path / "c.pt", resume=True, progress=lambda m: None)
    assert [h["epoch"] for h in c["history"]] == [0, 1, 2]
    np.testing.assert_allclose([h["val_loss"] for h in c["history"]], [h["val_loss"] for h in a["history"]],
                               rtol=1e-5)


def test_residual_model_starts_as_the_linear_corrector(rng):
    from dpclite.learning.correct import LoadedCorrector

    train = [_fake_data(rng, "00", m=20)]
    val = [_fake_data(rng, "01", m=20)]
    payload = train_network(train, val, _config(model="dpcnet-residual", epochs=1, lr=1e-12),
                            progress=lambda m: None)
    s = val[0].samples((4,), "nonoverlapping")
    lin = LinearCorrector.from_state(payload["linear"])
    got = LoadedCorrector(payload).predict(s, {"01": val[0].frames})
    np.testing.assert_allclose(got, lin.predict(s.xi_vo), atol=1e-6)


@pytest.mark.slow
def test_a_nan_loss_stops_training_and_keeps_the_checkpoint(rng, tmp_path, monkeypatch):
    from dpclite.learning import corrector

    train = [_fake_data(rng, "00", m=20)]
    val = [_fake_data(rng, "01", m=20)]
    out = tmp_path / "m.pt"
    train_network(train, val, _config(epochs=1), out=out, progress=lambda m: None)
    before = out.read_bytes()
    real, calls = corrector.loss_value, []

    def poisoned(*args):  # call 1 is the untrained validation batch; call 3 the second training batch
        calls.append(1)
        loss = real(*args)
        return loss * float("nan") if len(calls) == 3 else loss

    monkeypatch.setattr(corrector, "loss_value", poisoned)
    with pytest.raises(TrainingError, match=r"epoch 1, training batch 2: the loss is nan"):
        train_network(train, val, _config(epochs=1), out=out, progress=lambda m: None)
    assert out.read_bytes() == before


@pytest.mark.parametrize("loss, target", [("yaw", "yaw"), ("so3", "rotation"), ("se3", "pose")])
def test_the_loss_covariance_is_stored_and_a_loaded_model_reports_its_loss(rng, tmp_path, loss, target):
    """Training weighs every loss by the inverse spread of the training targets (eqs. 2, 5-6, 17; for yaw the
    1-D Sigma^-1, the inverse of their yaw variance) and stores that Sigma with the model ("covariance":
    6x6, 3x3 or 1x1): a loaded model reports the same validation loss as training measured."""
    from dpclite.learning.correct import LoadedCorrector
    from dpclite.learning.losses import correction_covariance, yaw_variance
    from dpclite.learning.targets import CorrectionSamples

    train = [_fake_data(rng, "00", m=24)]
    val = [_fake_data(rng, "01", m=24)]
    out = tmp_path / "m.pt"
    config = _config(loss=loss, epochs=1)
    payload = train_network(train, val, config, out=out, progress=lambda m: None)
    T = CorrectionSamples.concatenate([d.samples(config.dps, "all") for d in train]).T_target
    want = {"yaw": [[yaw_variance(T)]], "rotation": correction_covariance(T[:, :3, :3]),
            "pose": correction_covariance(T)}[target]
    saved = load_checkpoint(out)
    assert payload["target"] == saved["target"] == target
    np.testing.assert_allclose(saved["covariance"], want, rtol=1e-10)
    assert saved["covariance"] == payload["covariance"]
    loaded = LoadedCorrector(saved)
    np.testing.assert_allclose(loaded.loss_precision(), np.linalg.inv(want), rtol=1e-8)
    v = val[0].samples((config.resolved_val_dp(),), "nonoverlapping")
    assert loaded.loss(v, {"01": val[0].frames}) == pytest.approx(saved["best_val_loss"], rel=1e-4)
    # the untrained network (the identity) on validation: about 1 + mean^2 / var for yaw, not ~1e-7 rad^2
    assert saved["history"][0]["val_loss"] > 0.1


def test_too_few_samples_is_a_clear_error(rng):
    train = [_fake_data(rng, "00", m=6)]
    val = [_fake_data(rng, "01", m=6)]
    with pytest.raises(ValueError, match="samples"):
        train_network(train, val, _config(dps=(5,), val_dp=5), progress=lambda m: None)


@pytest.mark.slow
def test_the_small_dpcnet_learns_a_planted_yaw_only_with_the_weighted_loss(rng):
    """Yaw targets of spread 2e-4 rad that the images determine: weighted by the inverse yaw variance the
    small DPC-Net fits them in a few hundred Adam steps (R^2 about 0.97); with the raw rad^2 loss its largest
    gradient is ~2e-8, at Adam's epsilon (1e-8), and the fit stays at R^2 ~ 0."""
    from dpclite.learning.corrector import NetworkCorrector, loss_value, target_precision, target_scale

    torch.set_num_threads(2)
    n = 96
    x = torch.as_tensor(rng.normal(size=(n, 2, 3, 16, 48)).astype(np.float32))
    z = x[:, 1].mean(dim=(1, 2, 3)) - x[:, 0].mean(dim=(1, 2, 3))  # the change of brightness over the window
    yaws = 2e-4 * ((z - z.mean()) / z.std()).double().numpy() + 1e-5
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, 0, 0] = T[:, 2, 2] = np.cos(yaws)
    T[:, 0, 2], T[:, 2, 0] = np.sin(yaws), -np.sin(yaws)
    Tt = torch.as_tensor(T, dtype=torch.float32)
    P = torch.as_tensor(target_precision(T, "yaw"), dtype=torch.float32)
    r2, grad = {}, {}
    for name, precision in (("weighted", P), ("raw", None)):
        torch.manual_seed(0)
        model = NetworkCorrector(DPCNet("small", 3, "yaw", input_size=(16, 48)), target_scale(T, "yaw"))
        opt = torch.optim.Adam(model.parameters(), lr=1e-3)
        order = np.random.default_rng(1)
        for step in range(200):
            idx = torch.as_tensor(order.choice(n, 16, replace=False))
            loss = loss_value(model.output(x[idx], None, None), Tt[idx], "yaw", precision)
            opt.zero_grad()
            loss.backward()
            if step == 0:
                grad[name] = max(float(p.grad.abs().max()) for p in model.parameters() if p.grad is not None)
            opt.step()
        model.eval()
        with torch.no_grad():
            pred = model.output(x, None, None)[:, 0].double().numpy()
        r2[name] = 1 - np.mean((pred - yaws) ** 2) / np.var(yaws)
    assert 1e-3 < grad["weighted"] < 1e3 and grad["raw"] < 1e-6, grad
    assert r2["weighted"] > 0.5 and r2["raw"] < 0.2, r2


@pytest.mark.slow
def test_train_and_correct_from_the_command_line(tiny_world, tmp_path, capsys, monkeypatch):
    from dpclite.__main__ import main
    from dpclite.datasets.kitti import read_poses

    monkeypatch.setenv("DPCLITE_DATA", str(tmp_path / "data"))
    root = str(tiny_world)
    lin, net = tmp_path / "lin.pt", tmp_path / "net.pt"
    assert main(["train", "--data", root, "--train", "00", "--val", "01", "--model", "linear", "--out", str(lin)]) == 0
    assert main(["train", "--data", root, "--train", "00", "--val", "01", "--camera", "gray", "--epochs", "1",
                 "--out", str(net)]) == 0
    capsys.readouterr()
    for model in (lin, net):
        for fuse in ("none", "posegraph"):
            out, stats = tmp_path / f"{model.stem}_{fuse}.txt", tmp_path / f"{model.stem}_{fuse}.json"
            assert main(["correct", "--data", root, "--sequence", "02", "--model", str(model), "--fuse", fuse,
                         "--out", str(out), "--stats", str(stats)]) == 0
            poses = read_poses(out)
            assert poses.shape == (40, 4, 4) and np.allclose(poses[0], np.eye(4))
            import json

            windows = json.loads(stats.read_text())["windows"]
            assert [w["start"] for w in windows] == list(range(0, 36, 4)) and len(windows[0]["xi"]) == 6
    # two networks of other seeds: --model A B corrects with the mean of their corrections
    net2 = tmp_path / "net2.pt"
    assert main(["train", "--data", root, "--train", "00", "--val", "01", "--camera", "gray", "--epochs", "1",
                 "--seed", "1", "--out", str(net2)]) == 0
    single = []
    for model in (net, net2):
        assert main(["correct", "--data", root, "--sequence", "02", "--model", str(model), "--fuse", "none",
                     "--out", str(tmp_path / "one.txt"), "--stats", str(tmp_path / "one.json")]) == 0
        single.append([w["xi"] for w in json.loads((tmp_path / "one.json").read_text())["windows"]])
    assert main(["correct", "--data", root, "--sequence", "02", "--model", str(net), str(net2), "--fuse", "none",
                 "--out", str(tmp_path / "both.txt"), "--stats", str(tmp_path / "both.json")]) == 0
    both = json.loads((tmp_path / "both.json").read_text())
    assert both["models"] == [str(net), str(net2)] and "the mean of 2 models" in capsys.readouterr().err
    np.testing.assert_allclose([w["xi"] for w in both["windows"]], np.mean(single, axis=0), atol=1e-12)
    # bad input: one line, exit code 2
    for argv, needle in ((["correct", "--data", root, "--sequence", "07", "--model", str(net), "--out", "x.txt"], "07"),
                         (["correct", "--data", root, "--sequence", "02", "--model", str(net), str(lin),
                           "--out", "x.txt"], "kind"),
                         (["correct", "--data", root, "--sequence", "02", "--model", str(net), "--camera", "colour",
                           "--out", "x.txt"], "gray"),
                         (["correct", "--data", root, "--sequence", "02", "--model", str(tmp_path / "none.pt"),
                           "--out", "x.txt"], "none.pt"),
                         (["train", "--data", root, "--train", "00", "--val", "01", "--dp", "45", "--epochs", "1",
                           "--camera", "gray", "--out", str(tmp_path / "z.pt")], "samples")):
        assert main(argv) == 2, argv
        last = capsys.readouterr().err.strip().splitlines()[-1]  # progress lines may come first
        assert last.startswith("dpclite ") and "error" in last and needle in last, last


def test_mirror_augmentation_is_the_mirrored_worlds_sample(rng):
    from dpclite.learning.dataset import MIRROR_T, CorrectionDataset, Normalisation

    d = _fake_data(rng, "00", m=30)
    d.vo[:] = se3_exp(rng.normal(0, 0.02, (30, 6))) @ d.vo  # a VO error in every direction, rotation included
    samples = d.samples((3, 4), "all")
    norm = Normalisation.fit([d.frames], samples, mono=False)
    ds = CorrectionDataset(samples, {"00": d.frames}, norm, mirror=True)
    n = len(samples)
    assert len(ds) == 2 * n and len(CorrectionDataset(samples, {"00": d.frames}, norm)) == n
    # the mirrored world's own samples: its poses S P S, built by the same code as any other
    mirrored = SequenceData("00", MIRROR_T @ d.gt @ MIRROR_T, MIRROR_T @ d.vo @ MIRROR_T, d.frames).samples((3, 4), "all")
    for k in (0, 7, n - 1):
        x, _, xi_hat, T, _ = ds[n + k]
        assert np.allclose(xi_hat.numpy(), mirrored.xi_vo[k], atol=1e-6)  # MIRROR_XI agrees with se3_log
        assert np.allclose(T.numpy(), mirrored.T_target[k], atol=1e-6)
        assert not np.allclose(mirrored.xi_vo[k], samples.xi_vo[k], atol=1e-4)  # the mirror changed something
        # images: the mirrored left camera is the right one, flipped left to right
        x0 = ds[k][0]
        c = d.frames.shape[-1]
        assert torch.equal(x[:, :c], torch.flip(x0[:, c:], dims=[-1]))
        assert torch.equal(x[:, c:], torch.flip(x0[:, :c], dims=[-1]))
    mono = CorrectionDataset(samples, {"00": d.frames}, norm, mono=True, mirror=True)
    assert torch.equal(mono[n][0], torch.flip(ds[0][0][:, 3:], dims=[-1]))


def test_an_unknown_augmentation_is_refused(rng):
    with pytest.raises(ValueError, match="--augment"):
        train_network([_fake_data(rng, "00")], [_fake_data(rng, "01")], _config(augment="rotate"), progress=lambda m: None)


def test_max_samples_caps_every_epoch(rng):
    torch.set_num_threads(2)
    payload = train_network([_fake_data(rng, "00")], [_fake_data(rng, "01")],
                            _config(epochs=2, max_samples_per_epoch=20), progress=lambda m: None)
    for h in payload["history"][1:]:
        assert round(h["samples_per_s"] * h["seconds"]) == 20  # of 168 windows (60 frames: 57 + 56 + 55 at dp 3, 4, 5)
    assert payload["n_train"] == 168


def test_load_sequences_runs_the_missing_vo_side_by_side_and_matches_one_load_each(tiny_world, tmp_path, monkeypatch):
    from dpclite import parallel
    from dpclite.learning.dataset import load_sequence, load_sequences

    monkeypatch.setenv("DPCLITE_DATA", str(tmp_path / "data"))  # nothing cached yet
    monkeypatch.setenv("DPCLITE_WORKERS", "2")
    launched = []
    real = parallel.python_process
    monkeypatch.setattr(parallel, "python_process", lambda *a, **k: launched.append(a[2]) or real(*a, **k))
    many = load_sequences(tiny_world, ["00", "01", "02"], "gray", (16, 48), progress=False)
    assert sorted(launched) == ["00", "01", "02"]  # each VO in its own process
    assert [d.seq_id for d in many] == ["00", "01", "02"]
    for d in many:
        one = load_sequence(tiny_world, d.seq_id, "gray", (16, 48), progress=False)  # read from the caches
        assert np.array_equal(one.frames, d.frames) and np.array_equal(one.vo, d.vo) and np.array_equal(one.gt, d.gt)
        assert one.frames.shape[2:] == (16, 48, 1) and len(one.vo) == len(one.gt) == len(one.frames)
    assert sorted(launched) == ["00", "01", "02"]  # nothing ran again
    blind = load_sequences(tiny_world, ["01"], None, (16, 48), progress=False)[0]
    assert blind.frames is None and np.array_equal(blind.vo, many[1].vo)


def _blind_samples(rng, n=400, failures=(17, 90, 233, 311)):
    """Windows whose target is a fixed linear function of the VO's estimate plus small noise, but for a
    few gross VO failures with targets a hundred times larger."""
    from dpclite.learning.targets import CorrectionSamples

    xi_vo = rng.normal(scale=[0.3, 0.02, 2.0, 0.01, 0.02, 0.01], size=(n, 6))
    A = np.zeros((7, 6))
    A[2, 2], A[6, 4], A[6, 0] = -0.01, 0.002, 0.01  # a scale error, a pitch bias, a lateral offset
    xi_t = np.hstack([xi_vo, np.ones((n, 1))]) @ A + rng.normal(scale=1e-3, size=(n, 6))
    xi_t[list(failures)] += rng.normal(scale=0.3, size=(len(failures), 6))
    eye = np.tile(np.eye(4), (n, 1, 1))
    return CorrectionSamples(seq=np.array(["00"] * n), start=np.arange(n), dp=np.full(n, 4), T_true=eye, T_vo=eye,
                             T_target=eye, xi_target=xi_t, xi_vo=xi_vo), A


def test_the_gross_failure_screen_drops_the_failed_windows_only(rng):
    from dpclite.learning.targets import gross_failure_free

    samples, _ = _blind_samples(rng)
    keep = gross_failure_free(samples, 6.0)
    assert sorted(np.nonzero(~keep)[0]) == [17, 90, 233, 311]
    assert gross_failure_free(samples, 1.0).sum() < 0.9 * len(samples)  # a tight screen drops ordinary windows too
    flat = samples.subset(np.arange(50))
    flat.xi_target[:, 3] = 0.0  # a component that never varies screens nothing
    assert gross_failure_free(flat, 6.0).sum() >= 48
    for k in (0.0, -1.0, float("nan")):
        with pytest.raises(ValueError, match="k > 0"):
            gross_failure_free(samples, k)


def test_trim_keeps_the_linear_fit_off_the_gross_failures(rng):
    from dpclite.learning.baselines import LinearCorrector
    from dpclite.learning.train import TrainConfig, training_samples

    samples, A = _blind_samples(rng)

    class One:  # a loaded sequence whose windows are these samples
        def samples(self, dps, windows):
            return samples

    plain = training_samples([One()], TrainConfig(model="linear"))
    trimmed = training_samples([One()], TrainConfig(model="linear", trim=6.0))
    assert len(plain) == 400 and len(trimmed) == 396
    X = LinearCorrector.design(trimmed.xi_vo)  # the ordinary windows
    err = {name: np.abs(X @ (LinearCorrector().fit(s).A - A)).max() for name, s in (("plain", plain), ("trimmed", trimmed))}
    assert err["trimmed"] < 1e-3 and err["plain"] > 5 * err["trimmed"], err


def test_trim_is_part_of_a_models_key_only_when_set(tiny_world):
    from dataclasses import asdict

    from dpclite import experiment
    from dpclite.cache import dataset_files, fingerprint

    fold = experiment.folds(tiny_world)[0]
    plain = experiment.train_config("linear", exp="plain", camera="gray")
    # the key of a model trained before --trim existed: its configuration without the field
    old = {k: v for k, v in asdict(plain).items() if k != "trim"}
    key = fingerprint({"kind": "corrector", "config": old, "train": list(fold.train), "val": fold.val,
                       "vo": experiment.vo_identity()},
                      files=dataset_files(tiny_world, list(fold.train) + [fold.val]), root=tiny_world)
    assert experiment.corrector_path(tiny_world, fold, plain).name == f"linear-se3-gray-{key[:16]}.pt"
    trimmed = experiment.train_config("linear", exp="plain", camera="gray", trim=5.0)
    assert experiment.corrector_path(tiny_world, fold, trimmed) != experiment.corrector_path(tiny_world, fold, plain)


def test_train_trim_from_the_command_line(tiny_world, tmp_path, capsys, monkeypatch):
    from dpclite.__main__ import main
    from dpclite.learning.train import load_checkpoint

    monkeypatch.setenv("DPCLITE_DATA", str(tmp_path / "data"))
    base = ["train", "--data", str(tiny_world), "--train", "00", "01", "--val", "02", "--model", "linear"]
    assert main(base + ["--out", str(tmp_path / "all.pt")]) == 0
    assert main(base + ["--trim", "2", "--out", str(tmp_path / "trim.pt")]) == 0
    every, screened = load_checkpoint(tmp_path / "all.pt"), load_checkpoint(tmp_path / "trim.pt")
    assert screened["config"]["trim"] == 2.0 and every["config"]["trim"] is None
    assert screened["n_train"] < every["n_train"]
    capsys.readouterr()
    assert main(base + ["--trim", "0", "--out", str(tmp_path / "bad.pt")]) == 2
    assert "--trim" in capsys.readouterr().err


def _old_normalisation(frames, mono):
    """The formula ``Normalisation.fit`` had: every frame concatenated into one float64 array."""
    pix = np.concatenate([f[:, :1] if mono else f for f in frames], axis=0).astype(np.float64)
    c = pix.shape[-1]
    return pix.reshape(-1, c).mean(axis=0), pix.reshape(-1, c).std(axis=0) + 1e-3


@pytest.mark.parametrize("mono", [False, True])
@pytest.mark.parametrize("channels", [3, 1])
def test_the_image_normalisation_streams_to_the_concatenated_mean_and_std(rng, mono, channels):
    from dpclite.learning.dataset import Normalisation

    gt, vo = _drive(rng, 30)
    samples = correction_samples(gt, vo, (3,), "all")
    # sequences of different lengths, each with its own brightness (so the merge of their statistics counts)
    frames = [np.clip(rng.normal(mu, 40, (m, 2, 12, 20, channels)), 0, 255).astype(np.uint8)
              for m, mu in ((7, 40), (1, 200), (13, 128), (4, 90))]
    norm = Normalisation.fit(frames, samples, mono)
    mean, std = _old_normalisation(frames, mono)
    np.testing.assert_allclose(norm.image_mean, mean, rtol=1e-9)
    np.testing.assert_allclose(norm.image_std, std, rtol=1e-9)
    assert norm.image_mean.shape == norm.image_std.shape == (channels,)
    np.testing.assert_allclose(norm.xi_mean, samples.xi_vo.mean(axis=0))
    # a sequence of constant frames: std 0 (+ the 1e-3 floor), as before
    flat = [np.full((3, 2, 4, 5, channels), 17, dtype=np.uint8)]
    np.testing.assert_allclose(Normalisation.fit(flat, samples, mono).image_std, 1e-3, rtol=1e-9)
    with pytest.raises(ValueError, match="no frame"):
        Normalisation.fit([np.zeros((0, 2, 4, 5, channels), np.uint8)], samples, mono)


def test_the_image_normalisation_holds_one_frame_of_float64_at_a_time(rng):
    """A KITTI fold at 120 x 400 RGB is about 55 GB as one float64 array: the fit streams over the frames."""
    import tracemalloc

    from dpclite.learning.dataset import Normalisation

    gt, vo = _drive(rng, 30)
    samples = correction_samples(gt, vo, (3,), "all")
    frames = [rng.integers(0, 256, (m, 2, 32, 96, 3), dtype=np.uint8) for m in (40, 25, 30)]  # 1.75 MB of uint8
    one_frame = 2 * 32 * 96 * 3 * 8  # bytes of one stereo frame in float64
    concatenated = sum(f.size for f in frames) * 8
    tracemalloc.start()
    try:
        Normalisation.fit(frames, samples, False)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    # one frame of float64 and numpy's fixed-size ufunc buffers (8192 elements), never two frames at once
    assert peak < 2 * one_frame and peak < concatenated / 40, (peak, one_frame, concatenated)


def test_train_and_correct_share_the_checkpoint_module_and_import_neither_other():
    """One module for the file format (save, load, the loaded corrector): no import cycle in the package."""
    import ast
    from pathlib import Path

    import dpclite.learning as learning

    folder = Path(learning.__file__).parent

    def imported(name):
        tree = ast.parse((folder / f"{name}.py").read_text())
        return {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}

    assert "dpclite.learning.checkpoint" in imported("train") & imported("correct")
    assert "dpclite.learning.correct" not in imported("train") and "dpclite.learning.train" not in imported("correct")
    from dpclite.learning import checkpoint, correct, train

    assert train.load_checkpoint is checkpoint.load_checkpoint and correct.LoadedCorrector is checkpoint.LoadedCorrector
