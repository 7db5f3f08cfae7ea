"""``dpclite.experiment``: one training budget per scale and the model cache the chapters and ``paper`` share."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from dpclite import experiment


def test_train_config_follows_the_scale_and_the_experiments_dp():
    small = experiment.train_config("dpcnet", "so3", "distorted", scale="small")
    assert (small.dps, small.val_dp, small.preset, small.epochs) == ((2, 3, 4), 3, "small", experiment.EPOCHS["small"])
    full = experiment.train_config("dpcnet", exp="plain", scale="full")
    assert (full.dps, full.val_dp, full.preset, full.epochs) == ((3, 4, 5), 4, "paper", 30)
    assert experiment.train_config("linear", epochs=2, scale="small").epochs == 2
    capped = experiment.train_config("dpcnet", scale="small", augment="mirror", max_samples=500)
    assert (capped.augment, capped.max_samples_per_epoch) == ("mirror", 500)
    assert (small.augment, small.max_samples_per_epoch) == ("none", experiment.MAX_SAMPLES["small"])
    assert full.max_samples_per_epoch is None  # full scale: every training window, every epoch
    assert experiment.MAX_SAMPLES["small"] > 0
    with pytest.raises(ValueError, match="experiment"):
        experiment.train_config("dpcnet", exp="undistorted")


def test_the_experiments_world_is_the_kitti_preset(monkeypatch, tmp_path):
    from dpclite.datasets import sim

    built = {}
    monkeypatch.setattr(sim, "synthetic_dataset", lambda scale=None, **kw: built.update(scale=scale, **kw) or tmp_path)
    assert experiment.synthetic_root("small") == tmp_path
    assert built["preset"] == experiment.PRESET == "kitti" and built["scale"] == "small"


def test_camera_is_colour_only_when_every_sequence_has_colour_images(tiny_world, tiny_world_with_colour):
    import shutil

    from dpclite.datasets.kitti import list_sequences

    assert experiment.camera(tiny_world) == "gray"  # the tiny world has the gray pair only
    assert experiment.camera(tiny_world_with_colour) == "colour"
    last = list_sequences(tiny_world_with_colour)[-1]
    shutil.rmtree(tiny_world_with_colour / "sequences" / last / "image_3")
    assert experiment.camera(tiny_world_with_colour) == "gray"  # one sequence without a colour pair: gray for all


def test_the_model_path_is_keyed_on_config_fold_and_content(tiny_world, tmp_path, monkeypatch):
    import shutil

    monkeypatch.setenv("DPCLITE_DATA", str(tmp_path / "data"))
    fold = experiment.folds(tiny_world)[0]
    cfg = experiment.train_config("linear", scale="small")
    a = experiment.corrector_path(tiny_world, fold, cfg)
    assert a.parent == experiment.models_dir() and a == experiment.corrector_path(tiny_world, fold, cfg)
    assert experiment.corrector_path(tiny_world, fold, experiment.train_config("constant", scale="small")) != a
    assert experiment.corrector_path(tiny_world, experiment.Fold(fold.train, fold.test[0], (fold.val,)), cfg) != a
    copy = tmp_path / "copy"
    shutil.copytree(tiny_world, copy)
    assert experiment.corrector_path(copy, fold, cfg) == a  # same content elsewhere: the same model
    pose = copy / "poses" / f"{fold.train[0]}.txt"
    pose.write_text(pose.read_text().replace("0", "1", 1))
    assert experiment.corrector_path(copy, fold, cfg) != a  # other content: another model


def test_the_model_path_is_keyed_on_the_vo_whose_output_it_learns(tiny_world, tmp_path, monkeypatch):
    """The training targets are the S-VO's errors (eq. 1): another S-VO (its CACHE_VERSION bumped, or
    other default parameters) makes another model, so that a model trained on the old S-VO is not reused."""
    from dataclasses import replace

    from dpclite.odometry import vo

    monkeypatch.setenv("DPCLITE_DATA", str(tmp_path / "data"))
    fold = experiment.folds(tiny_world)[0]
    cfg = experiment.train_config("dpcnet", scale="small")
    a = experiment.corrector_path(tiny_world, fold, cfg)
    with monkeypatch.context() as m:
        m.setattr(vo, "CACHE_VERSION", vo.CACHE_VERSION + 1)
        assert experiment.corrector_path(tiny_world, fold, cfg) != a
    default = vo.VOParams()
    with monkeypatch.context() as m:
        m.setattr(vo, "VOParams", lambda: replace(default, gate_patience=default.gate_patience + 1))
        assert experiment.corrector_path(tiny_world, fold, cfg) != a
    assert experiment.corrector_path(tiny_world, fold, cfg) == a


def test_rotation_and_yaw_networks_are_keyed_anew_after_the_six_channel_block_and_the_weighted_yaw_loss(
        tiny_world, tmp_path, monkeypatch):
    """Models cached before the rotation and yaw networks kept six channels in their last 3x3 block (and before
    the yaw loss was weighted by the inverse yaw variance) must not be reused; the pose networks and the blind
    correctors did not change and keep their keys."""
    from dataclasses import asdict

    from dpclite.cache import dataset_files, fingerprint

    monkeypatch.setenv("DPCLITE_DATA", str(tmp_path / "data"))
    fold = experiment.folds(tiny_world)[0]

    def old_name(config):  # corrector_path's key before the model version
        key = {k: v for k, v in asdict(config).items() if k != "trim" or v is not None}
        h = fingerprint({"kind": "corrector", "config": key, "train": list(fold.train), "val": fold.val,
                         "vo": experiment.vo_identity()},
                        files=dataset_files(tiny_world, list(fold.train) + [fold.val]), root=tiny_world)
        return f"{config.model}-{config.loss}-{config.camera}-{h[:16]}.pt"

    for model, loss, same in (("dpcnet", "yaw", False), ("dpcnet", "so3", False), ("dpcnet-residual", "yaw", False),
                              ("dpcnet", "se3", True), ("dpcnet-residual", "se3", True), ("linear", "se3", True),
                              ("constant", "se3", True)):
        config = experiment.train_config(model, loss, camera="gray", scale="small")
        name = experiment.corrector_path(tiny_world, fold, config).name
        assert (name == old_name(config)) == same, (model, loss)


class _Killed(Exception):
    pass


@pytest.mark.slow
def test_an_interrupted_training_is_resumed_not_taken_as_done(tiny_world, tmp_path, monkeypatch):
    from dpclite.learning.train import load_checkpoint

    torch.set_num_threads(2)
    monkeypatch.setenv("DPCLITE_DATA", str(tmp_path / "data"))
    fold = experiment.folds(tiny_world)[0]
    cfg = experiment.train_config("dpcnet", exp="plain", camera="gray", epochs=2, scale="small")

    def killed_in_epoch_2(message):
        if message.startswith("epoch 2/"):
            raise _Killed  # after epoch 1's checkpoint and .last were written, before epoch 2's

    with pytest.raises(_Killed):
        experiment.trained_corrector(tiny_world, fold, cfg, progress=killed_in_epoch_2)
    path = experiment.corrector_path(tiny_world, fold, cfg)
    last = path.with_name(path.name + ".last")
    assert path.is_file() and last.is_file() and load_checkpoint(path)["epoch"] == 1

    said = []
    again = experiment.trained_corrector(tiny_world, fold, cfg, progress=said.append)
    assert again == path and said[0].startswith("resuming"), said
    assert not any(m.startswith("epoch 1/") for m in said)  # epoch 1 was not trained again
    done = load_checkpoint(path)
    assert not last.exists() and done["epoch"] == 2 and "vo_error_covariance" in done
    said.clear()
    assert experiment.trained_corrector(tiny_world, fold, cfg, progress=said.append) == path and not said


def _layout(root: Path, ids) -> Path:
    for s in ids:
        (root / "sequences" / s).mkdir(parents=True)
    return root


def test_folds_one_per_chosen_test_sequence(tmp_path):
    world = _layout(tmp_path / "world", ["00", "01", "02", "03"])
    Fold = experiment.Fold
    # default: one fold, the last sequence for test, the one before it for validation
    assert experiment.folds(world) == [Fold(("00", "01"), "02", ("03",))]
    assert experiment.folds(world, ["03"]) == experiment.folds(world) == experiment.folds(world, "03")
    # each chosen test sequence its own fold: validation the sequence before it (cyclic), training the rest
    assert experiment.folds(world, ["00", "02"]) == [Fold(("01", "02"), "03", ("00",)),
                                                     Fold(("00", "03"), "01", ("02",))]
    # "all": every sequence the test sequence once (leave-one-out)
    assert [f.test for f in experiment.folds(world, "all")] == [("00",), ("01",), ("02",), ("03",)]
    assert experiment.folds(world, ["all"]) == experiment.folds(world, "all")
    for bad, needle in ((["04"], "04"), (["01", "01"], "twice"), ([], "at least one"), (["all", "01"], "all")):
        with pytest.raises(ValueError, match=needle):
            experiment.folds(world, bad)
    # a KITTI download: any of the paper's residential sequences, validation the next one of them
    kitti = _layout(tmp_path / "kitti", [f"{k:02d}" for k in range(11)])
    assert [f.test for f in experiment.folds(kitti)] == [("00",), ("02",), ("05",)]
    f08 = experiment.folds(kitti, ["08"])[0]
    assert f08.val == "09" and set(f08.train) == set(experiment.PAPER_SEQUENCES) - {"08", "09"}
    with pytest.raises(ValueError, match="01"):
        experiment.folds(kitti, ["01"])  # not one of the residential sequences the paper keeps
    assert [f.test[0] for f in experiment.folds(kitti, "all")] == list(experiment.PAPER_SEQUENCES)
