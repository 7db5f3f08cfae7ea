"""Content fingerprints (dpclite.cache): keys follow the bytes and the parameters, not the paths."""

from __future__ import annotations

import os
import shutil

import numpy as np
import pytest

from dpclite import cache
from dpclite.datasets import distortion, subsample


@pytest.fixture(autouse=True)
def own_data_dir(monkeypatch, tmp_path):
    monkeypatch.setenv("DPCLITE_DATA", str(tmp_path / "data"))
    monkeypatch.setattr(cache, "_MEMO", None)


def _age(path, seconds=10.0):
    st = os.stat(path)
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns - int(seconds * 1e9)))


def test_fingerprint_follows_content_and_params_not_paths(tmp_path):
    a = tmp_path / "a" / "x.txt"
    b = tmp_path / "b" / "x.txt"
    a.parent.mkdir()
    b.parent.mkdir()
    a.write_text("hello")
    shutil.copyfile(a, b)
    assert cache.fingerprint({"k": 1}, files=[a], root=a.parent) == cache.fingerprint({"k": 1}, files=[b], root=b.parent)
    assert cache.fingerprint({"k": 1}, files=[a]) != cache.fingerprint({"k": 2}, files=[a])
    key = cache.fingerprint({"k": 1}, files=[a])
    a.write_text("hellO")  # same size, new content
    assert cache.fingerprint({"k": 1}, files=[a]) != key
    with pytest.raises(FileNotFoundError, match="missing.txt"):
        cache.fingerprint(None, files=[tmp_path / "missing.txt"])


def test_digests_are_remembered_on_the_stamp_and_redone_after_a_rewrite(tmp_path):
    f = tmp_path / "img.bin"
    f.write_bytes(b"1" * 1000)
    _age(f)
    first = cache.file_digest(f)
    cache.save_memo()
    assert (tmp_path / "data" / "cache" / "digests.json").is_file()
    cache._MEMO = None  # a new process reads the memo back
    assert cache.file_digest(f) == first and len(cache._memo()) == 1
    f.write_bytes(b"2" * 1000)  # rewritten in place, same size
    _age(f, 5.0)  # a different (older) stamp than before
    assert cache.file_digest(f) != first


def test_a_just_written_file_is_hashed_every_time(tmp_path):
    f = tmp_path / "new.bin"
    f.write_bytes(b"a" * 64)
    d1 = cache.file_digest(f)
    st = os.stat(f)
    f.write_bytes(b"b" * 64)
    os.utime(f, ns=(st.st_atime_ns, st.st_mtime_ns))  # the same stamp: what a coarse clock gives
    assert cache.file_digest(f) != d1


def test_distortion_cache_notices_a_source_rebuilt_in_place(tmp_path, kitti_fake, rng):
    src = kitti_fake.make_dataset(tmp_path / "src", rng, seq="00", n=2, colour_n=None, size=(64, 32), n_listed=2)
    out = tmp_path / "dist"
    distortion.distort_dataset(src, out)
    before = distortion.source_fingerprint(src, ["00"])
    stamp = (out / "manifest.json").stat().st_mtime_ns
    distortion.distort_dataset(src, out)  # unchanged source: nothing is rewritten
    assert (out / "manifest.json").stat().st_mtime_ns == stamp
    kitti_fake.make_dataset(tmp_path / "src", np.random.default_rng(7), seq="00", n=2, colour_n=None, size=(64, 32),
                            n_listed=2)  # rebuilt in place: same paths, other pixels
    assert distortion.source_fingerprint(src, ["00"]) != before
    distortion.distort_dataset(src, out)
    assert (out / "manifest.json").stat().st_mtime_ns != stamp


def test_subsample_is_rebuilt_when_its_source_changes_in_place(tmp_path, kitti_fake, rng):
    src = kitti_fake.make_dataset(tmp_path / "src", rng, seq="00", n=3, colour_n=3, size=(32, 16), n_listed=3)
    out = tmp_path / "sub"
    subsample.subsample(src, out, size=(16, 8))
    cached = subsample.load_resized_cache(out, "00")
    kitti_fake.make_dataset(tmp_path / "src", np.random.default_rng(11), seq="00", n=3, colour_n=3, size=(32, 16),
                            n_listed=3)
    subsample.subsample(src, out, size=(16, 8))  # same request, new source content: rebuilt, no --force needed
    fresh = subsample.load_resized_cache(out, "00")
    assert not np.array_equal(cached, fresh)
