"""The numba cache is dropped when any kernel source changes (numba itself only checks each kernel's own file)."""
import importlib.util

from numba.core import config as numba_config

from pe_mujoco.core import kernel_cache


def test_a_changed_kernel_source_drops_the_cache(tmp_path, monkeypatch):
    package = tmp_path / "pkg"
    (package / "core" / "__pycache__").mkdir(parents=True)
    (package / "control" / "__pycache__").mkdir(parents=True)
    rules = package / "core" / "period.py"
    rules.write_text("@njit(cache=True)\ndef rules(): return 1\n")
    cached = package / "control" / "__pycache__" / "fused.rollout-1.py311.nbi"
    monkeypatch.setattr(kernel_cache, "PACKAGE", package)
    monkeypatch.setattr(kernel_cache, "STAMP", package / "__pycache__" / "stamp")
    monkeypatch.setattr(numba_config, "CACHE_DIR", "")
    kernel_cache.invalidate_if_sources_changed()           # first import: stamp written
    cached.write_text("compiled against rules() == 1")
    assert not kernel_cache.invalidate_if_sources_changed()  # nothing changed: cache kept
    assert cached.exists()
    rules.write_text("@njit(cache=True)\ndef rules(): return 2\n")
    assert kernel_cache.invalidate_if_sources_changed()      # the callee's file changed: the caller's cache goes
    assert not cached.exists()


def _import_file(name, path):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_a_changed_kernel_source_drops_the_kernels_under_numba_cache_dir(tmp_path, monkeypatch):
    """With NUMBA_CACHE_DIR set numba keeps the kernels in <dir>/<folder>_<sha1 of the folder>/: a real
    kernel is compiled there, found where kernel_cache looks, and dropped when a kernel source changes."""
    package, cache = tmp_path / "pkg", tmp_path / "numba-cache"
    (package / "core").mkdir(parents=True)
    source = package / "core" / "rules.py"
    source.write_text("from numba import njit\n\n\n@njit(cache=True)\ndef rules(x):\n    return x + 1\n")
    monkeypatch.setattr(numba_config, "CACHE_DIR", str(cache))
    monkeypatch.setattr(kernel_cache, "PACKAGE", package)
    monkeypatch.setattr(kernel_cache, "STAMP", package / "__pycache__" / "stamp")
    assert kernel_cache.numba_cache_dir() == str(cache)
    kernel_cache.invalidate_if_sources_changed()            # stamps written (nothing cached yet)
    assert kernel_cache.user_cache_stamp(cache).is_file() and kernel_cache.STAMP.is_file()
    assert _import_file("pe_mujoco_test_rules", source).rules(1) == 2      # compiled into NUMBA_CACHE_DIR
    folder = kernel_cache.user_cache_folder(cache, package / "core")
    cached = sorted(folder.glob("*.nb[ic]"))
    assert {p.suffix for p in cached} == {".nbi", ".nbc"}, sorted(cache.rglob("*"))
    assert not list((package / "core").rglob("*.nb[ic]"))    # numba wrote nothing next to the source
    assert not kernel_cache.invalidate_if_sources_changed()  # nothing changed: kept
    assert all(p.exists() for p in cached)
    source.write_text(source.read_text().replace("x + 1", "x + 2"))
    assert kernel_cache.invalidate_if_sources_changed()
    assert not any(p.exists() for p in cached)
    assert not kernel_cache.invalidate_if_sources_changed()


def test_each_cache_has_its_own_stamp(tmp_path, monkeypatch):
    """A source change seen while NUMBA_CACHE_DIR was unset still drops that cache on its next use."""
    package, cache = tmp_path / "pkg", tmp_path / "numba-cache"
    (package / "core").mkdir(parents=True)
    source = package / "core" / "period.py"
    source.write_text("@njit(cache=True)\ndef rules(): return 1\n")
    monkeypatch.setattr(kernel_cache, "PACKAGE", package)
    monkeypatch.setattr(kernel_cache, "STAMP", package / "__pycache__" / "stamp")
    monkeypatch.setattr(numba_config, "CACHE_DIR", str(cache))
    kernel_cache.invalidate_if_sources_changed()
    stale = kernel_cache.user_cache_folder(cache, package / "core") / "period.rules-1.py311.nbi"
    stale.parent.mkdir(parents=True)
    stale.write_text("compiled against rules() == 1")
    monkeypatch.setattr(numba_config, "CACHE_DIR", "")
    source.write_text("@njit(cache=True)\ndef rules(): return 2\n")
    assert kernel_cache.invalidate_if_sources_changed()      # the in-tree cache, while NUMBA_CACHE_DIR is unset
    assert stale.exists()
    monkeypatch.setattr(numba_config, "CACHE_DIR", str(cache))
    assert kernel_cache.invalidate_if_sources_changed()      # NUMBA_CACHE_DIR's own stamp is still the old one
    assert not stale.exists()
