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


def _reference_key(params, files, root):
    """The key's definition, spelled out slowly: SHA-1 of the parameters' JSON, then each file's
    name (resolved, relative to the resolved root) and the SHA-1 of its bytes."""
    import hashlib
    import json
    from pathlib import Path

    h = hashlib.sha1(json.dumps(params, sort_keys=True).encode())
    base = Path(root).resolve()
    for f in files:
        name = str(Path(f).resolve().relative_to(base))
        h.update(f"\0{name}\0{hashlib.sha1(Path(f).read_bytes()).hexdigest()}".encode())
    return h.hexdigest()


def test_the_key_is_its_definition_through_linked_folders_and_files(tmp_path):
    real = tmp_path / "real" / "seq"
    (real / "image_0").mkdir(parents=True)
    for k in range(3):
        (real / "image_0" / f"{k:06d}.png").write_bytes(bytes([k]) * (k + 5))
    (tmp_path / "outside.txt").write_text("calib")
    (real / "calib.txt").symlink_to(tmp_path / "outside.txt")  # a linked file resolves outside the folder
    (tmp_path / "view").symlink_to(tmp_path / "real")  # the dataset reached through a linked folder
    root = tmp_path / "view"
    files = [root / "seq" / "image_0" / f"{k:06d}.png" for k in (2, 0, 1)]
    assert cache.fingerprint({"k": 1}, files=files, root=root) == _reference_key({"k": 1}, files, root)
    with pytest.raises(ValueError):  # the linked file lies outside the root: no name relative to it
        cache.fingerprint(None, files=[root / "seq" / "calib.txt"], root=root)
    assert cache.fingerprint(None, files=[root / "seq" / "calib.txt"], root=tmp_path) == \
        _reference_key(None, [root / "seq" / "calib.txt"], tmp_path)


def test_many_files_hashed_side_by_side_give_the_key_of_its_definition(tmp_path):
    """Hundreds of files are hashed on several threads: the key is still the definition's, in the order
    given (a shuffled order gives another key), and a missing file is still named."""
    folder = tmp_path / "seq" / "image_0"
    folder.mkdir(parents=True)
    rng = np.random.default_rng(0)
    files = []
    for k in range(300):
        f = folder / f"{k:06d}.png"
        f.write_bytes(rng.integers(0, 256, size=int(rng.integers(1, 5000)), dtype=np.uint8).tobytes())
        _age(f)
        files.append(f)
    assert cache.fingerprint({"k": 1}, files=files, root=tmp_path) == _reference_key({"k": 1}, files, tmp_path)
    assert cache.fingerprint({"k": 1}, files=files, root=tmp_path) == _reference_key({"k": 1}, files, tmp_path)  # memo
    swapped = files[:100] + files[101:201] + [files[100]] + files[201:]
    assert cache.fingerprint({"k": 1}, files=swapped, root=tmp_path) == _reference_key({"k": 1}, swapped, tmp_path)
    assert cache.fingerprint({"k": 1}, files=swapped, root=tmp_path) != cache.fingerprint({"k": 1}, files=files, root=tmp_path)
    with pytest.raises(FileNotFoundError, match="missing.png"):
        cache.fingerprint(None, files=files + [folder / "missing.png"])


def test_dataset_files_lists_every_file_in_path_order(tmp_path):
    from pathlib import Path

    root = tmp_path / "ds"
    seq = root / "sequences" / "00"
    for sub in ("image_1", "image_0", "image_0/deeper"):
        (seq / sub).mkdir(parents=True, exist_ok=True)
    for rel in ("times.txt", "calib.txt", "image_1/000001.png", "image_1/000000.png", "image_0/000000.png",
                "image_0/deeper/x.bin", "image_0-notes.txt"):
        (seq / rel).write_text(rel)
    (seq / "linked.txt").symlink_to(seq / "times.txt")
    (seq / "broken.txt").symlink_to(seq / "nowhere.txt")
    (root / "poses").mkdir()
    (root / "poses" / "00.txt").write_text("poses")
    expected = sorted(p for p in Path(seq).rglob("*") if p.is_file()) + [root / "poses" / "00.txt"]
    assert cache.dataset_files(root, ["00"]) == expected
    with pytest.raises(FileNotFoundError, match="01"):
        cache.dataset_files(root, ["01"])
