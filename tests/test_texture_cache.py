"""The on-disk texture cache (dpclite.datasets.texture_cache): the same textures as make_textures,
kept between processes, rebuilt when the file is unusable."""

import numpy as np
import pytest

from dpclite.datasets import texture_cache
from dpclite.datasets.sim_render import make_textures


@pytest.fixture
def data_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("DPCLITE_DATA", str(tmp_path))
    texture_cache.textures.cache_clear()
    yield tmp_path
    texture_cache.textures.cache_clear()


def _assert_same(a, b):
    assert len(a.gray) == len(b.gray) and len(a.rgb) == len(b.rgb)
    for pa, pb in zip(a.gray + a.rgb, b.gray + b.rgb):
        assert len(pa) == len(pb)
        for la, lb in zip(pa, pb):
            assert la.dtype == lb.dtype
            np.testing.assert_array_equal(la, lb)
    np.testing.assert_array_equal(a.texel, b.texel)
    np.testing.assert_array_equal(a.shapes, b.shapes)


@pytest.mark.parametrize("extra", [False, True])
def test_cached_textures_equal_the_generated_ones(data_dir, extra):
    first = texture_cache.textures(5, extra)  # generated and written
    (path,) = (data_dir / "cache" / "textures").glob("*.npz")
    assert path.name.startswith(f"5-{int(extra)}-")
    texture_cache.textures.cache_clear()
    again = texture_cache.textures(5, extra)  # read back from the file
    assert again is not first
    _assert_same(again, make_textures(5, extra))


def test_each_seed_and_variant_has_its_own_file(data_dir):
    texture_cache.textures(5, False)
    texture_cache.textures(6, False)
    texture_cache.textures(5, True)
    assert len(list((data_dir / "cache" / "textures").glob("*.npz"))) == 3


def test_an_unreadable_file_is_rebuilt(data_dir):
    texture_cache.textures(5, False)
    (path,) = (data_dir / "cache" / "textures").glob("*.npz")
    path.write_bytes(b"not a zip file")
    texture_cache.textures.cache_clear()
    _assert_same(texture_cache.textures(5, False), make_textures(5, False))
    assert path.stat().st_size > 1000  # written again


def test_the_key_changes_with_the_renderer_code(monkeypatch):
    key = texture_cache.code_key()
    monkeypatch.setattr(texture_cache, "_SOURCES", texture_cache._SOURCES + (b"# an edit",))
    assert texture_cache.code_key() != key


def test_a_world_is_rendered_with_the_cached_textures(data_dir):
    from dpclite.datasets import sim

    params = sim.scale_params("small", preset="kitti")
    tex = sim.world_textures(params)
    extra = bool(params.repetitive_fraction or params.bland_fraction)
    assert texture_cache.cache_path(params.seed, extra).is_file()
    _assert_same(tex, make_textures(params.seed, extra))
