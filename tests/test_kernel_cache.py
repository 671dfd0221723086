"""The numba cache is dropped when any kernel source changes (numba itself only checks each kernel's own file)."""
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
    kernel_cache.invalidate_if_sources_changed()           # first import: stamp written
    cached.write_text("compiled against rules() == 1")
    assert not kernel_cache.invalidate_if_sources_changed()  # nothing changed: cache kept
    assert cached.exists()
    rules.write_text("@njit(cache=True)\ndef rules(): return 2\n")
    assert kernel_cache.invalidate_if_sources_changed()      # the callee's file changed: the caller's cache goes
    assert not cached.exists()
