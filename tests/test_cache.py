"""mtm_jax._cache: the persistent compilation cache is on by default where nobody chose one,
the user's own choice wins, and MTM_JAX_CACHE_DIR=off turns it off."""

import jax
import pytest

from mtm_jax import _cache


@pytest.fixture
def fresh(monkeypatch):
    """No cache folder set yet (the test session's is put back afterwards)."""
    before = jax.config.jax_compilation_cache_dir
    monkeypatch.setattr(_cache, "_checked", False)
    jax.config.update("jax_compilation_cache_dir", None)
    yield
    jax.config.update("jax_compilation_cache_dir", before)


def test_on_by_default_in_the_users_cache(fresh, monkeypatch, tmp_path):
    monkeypatch.delenv(_cache.ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert _cache.ensure_compilation_cache() == tmp_path / "xdg" / "mtm_jax" / "jax"
    assert jax.config.jax_compilation_cache_dir == str(tmp_path / "xdg" / "mtm_jax" / "jax")
    assert (tmp_path / "xdg" / "mtm_jax" / "jax").is_dir()
    jax.config.update("jax_compilation_cache_dir", str(tmp_path / "elsewhere"))
    assert _cache.ensure_compilation_cache() is None  # once per process
    assert jax.config.jax_compilation_cache_dir == str(tmp_path / "elsewhere")


@pytest.mark.parametrize("value", ["off", "0", "", "None"])
def test_turned_off_by_the_environment(fresh, monkeypatch, value):
    monkeypatch.setenv(_cache.ENV, value)
    assert _cache.cache_dir() is None
    assert _cache.ensure_compilation_cache() is None
    assert jax.config.jax_compilation_cache_dir is None


def test_the_users_own_folder_wins(fresh, monkeypatch, tmp_path):
    monkeypatch.setenv(_cache.ENV, str(tmp_path / "mine"))
    jax.config.update("jax_compilation_cache_dir", str(tmp_path / "theirs"))
    assert _cache.ensure_compilation_cache() is None
    assert jax.config.jax_compilation_cache_dir == str(tmp_path / "theirs")
    assert not (tmp_path / "mine").exists()
