"""Tests of dpclite.paths.may_build_in: which folders a builder may (re)write."""

from __future__ import annotations

from dpclite.paths import may_build_in


def test_a_builder_may_write_an_absent_empty_or_own_folder_only(tmp_path):
    assert may_build_in(tmp_path / "absent", ".mine")
    (tmp_path / "empty").mkdir()
    assert may_build_in(tmp_path / "empty", ".mine")
    foreign = tmp_path / "foreign"
    (foreign / "sequences").mkdir(parents=True)
    assert not may_build_in(foreign, ".mine")
    (foreign / ".theirs").write_text("")
    assert not may_build_in(foreign, ".mine")  # another builder's marker is not ours
    (foreign / ".mine").write_text("")
    assert may_build_in(foreign, ".mine")  # half built by us: its manifest is not written yet
    (foreign / ".mine").unlink()
    (foreign / "manifest.json").write_text("{}")
    assert may_build_in(foreign, ".mine")  # finished
