"""The course runner, the scale knob and the data folders."""

from __future__ import annotations

import nbformat
import pytest

from dpclite import paths
from dpclite.course import notebook_paths, run_notebook


def test_scale_knob_defaults_to_small_and_rejects_typos(monkeypatch):
    monkeypatch.delenv("DPCLITE_SCALE", raising=False)
    assert paths.scale() == "small" and not paths.is_full_scale()
    monkeypatch.setenv("DPCLITE_SCALE", "FULL")
    assert paths.is_full_scale()
    monkeypatch.setenv("DPCLITE_SCALE", "huge")
    with pytest.raises(ValueError, match="DPCLITE_SCALE"):
        paths.scale()


def test_kitti_root_names_a_bad_path(monkeypatch, tmp_path):
    monkeypatch.setenv("DPCLITE_KITTI", str(tmp_path / "nowhere"))
    with pytest.raises(FileNotFoundError, match="sequences"):
        paths.kitti_root()
    (tmp_path / "sequences").mkdir()
    monkeypatch.setenv("DPCLITE_KITTI", str(tmp_path))
    assert paths.kitti_root() == tmp_path


def test_data_dir_follows_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("DPCLITE_DATA", str(tmp_path / "d"))
    assert paths.data_dir() == tmp_path / "d" and (tmp_path / "d").is_dir()


def test_course_notebooks_are_in_chapter_order_and_stored_without_outputs():
    found = notebook_paths()
    names = [p.name for p in found]
    assert names == sorted(names) and names[0].startswith("01_")
    for path in found:
        nb = nbformat.read(path, as_version=4)
        for cell in nb.cells:
            if cell.cell_type == "code":
                assert not cell.outputs and cell.execution_count is None, f"{path.name} has stored outputs"


def _tiny_notebook(path, source):
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell(source)]
    nbformat.write(nb, path)


@pytest.mark.slow
def test_run_notebook_reports_success_and_failure(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    _tiny_notebook(tmp_path / "01_ok.ipynb", "x = 1 + 1\nassert x == 2")
    _tiny_notebook(tmp_path / "02_bad.ipynb", "assert 1 == 2, 'a claim that fails'")
    ok, elapsed, _ = run_notebook(tmp_path / "01_ok.ipynb", out, timeout=120)
    assert ok and elapsed > 0 and (out / "01_ok.ipynb").exists()
    ok, _, message = run_notebook(tmp_path / "02_bad.ipynb", out, timeout=120)
    assert not ok and "AssertionError" in message


def test_world_seed_knob_defaults_to_the_course_world_and_rejects_typos(monkeypatch):
    monkeypatch.delenv("DPCLITE_WORLD_SEED", raising=False)
    assert paths.world_seed() is None
    monkeypatch.setenv("DPCLITE_WORLD_SEED", " 7 ")
    assert paths.world_seed() == 7
    for bad in ("seven", "-1", "1.5"):
        monkeypatch.setenv("DPCLITE_WORLD_SEED", bad)
        with pytest.raises(ValueError, match="DPCLITE_WORLD_SEED"):
            paths.world_seed()
    with pytest.raises(ValueError, match="--world-seed"):
        paths.set_world_seed(-3)


def test_world_seed_picks_another_world_in_a_folder_of_its_own(monkeypatch):
    """One setting moves every synthetic world the course builds (both presets) to another seed,
    under another dataset name, so the default world's cache is never overwritten."""
    from dpclite.datasets import sim

    monkeypatch.delenv("DPCLITE_WORLD_SEED", raising=False)
    default = {preset: sim.scale_params("small", preset) for preset in ("clean", "kitti")}
    assert {p.seed for p in default.values()} == {sim.SimParams.seed}
    assert sim.dataset_name("small", default["kitti"], "kitti") == "small-kitti"
    monkeypatch.setenv("DPCLITE_WORLD_SEED", "")  # so that monkeypatch restores it after the next line
    paths.set_world_seed(11)  # as course --world-seed 11 does
    for preset, p0 in default.items():
        p = sim.scale_params("small", preset)
        assert p.seed == 11 and {**p.to_json(), "seed": p0.seed} == p0.to_json()  # nothing else changes
    assert sim.dataset_name("small", sim.scale_params("small", "kitti"), "kitti") == "small-kitti-seed11"
    assert sim.dataset_name("small", sim.scale_params("small"), None) == "small-seed11"


@pytest.mark.parametrize("command", ["course", "paper"])
def test_world_seed_is_a_flag_of_course_and_paper(command):
    from dpclite.__main__ import build_parser

    args = build_parser([command]).parse_args([command, "--world-seed", "5"])
    assert args.world_seed == 5
