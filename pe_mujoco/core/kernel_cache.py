"""Keep numba's on-disk kernel cache honest.

numba checks a cached kernel against the file that defines it only, not against the files of the
kernels it calls: after an edit to `core/period.py` alone, the cached kernels of
`control/fused.py` and `learn/qlambda.py` would keep the old rules. So the package hashes the
source of every file that defines a compiled kernel, and drops the whole cache when that hash
changes (one stamp file next to the cache). An installed package never changes, so this costs one
hash of a few files per import.
"""
from __future__ import annotations

import hashlib
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1]
STAMP = PACKAGE / "__pycache__" / "numba_sources.sha256"


def sources_digest() -> str:
    digest = hashlib.sha256()
    for path in sorted(PACKAGE.rglob("*.py")):
        text = path.read_bytes()
        if b"@njit" in text:
            digest.update(str(path.relative_to(PACKAGE)).encode() + b"\0" + text)
    return digest.hexdigest()


def invalidate_if_sources_changed() -> bool:
    """Remove the cached kernels (*.nbi, *.nbc) if any kernel source changed; True if it did.
    A read-only install is left alone (its sources cannot have changed)."""
    digest = sources_digest()
    try:
        if STAMP.is_file() and STAMP.read_text() == digest:
            return False
        for path in PACKAGE.rglob("__pycache__/*.nb[ic]"):
            path.unlink(missing_ok=True)
        STAMP.parent.mkdir(exist_ok=True)
        STAMP.write_text(digest)
    except OSError:
        return False
    return True
