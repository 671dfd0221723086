"""Keep numba's on-disk kernel cache honest.

numba checks a cached kernel against the file that defines it only, not against the files of the
kernels it calls: after an edit to `core/period.py` alone, the cached kernels of
`control/fused.py` and `learn/qlambda.py` would keep the old rules. So the package hashes the
source of every file that defines a compiled kernel, and drops the package's cached kernels when
that hash changes (one stamp file per cache). Each import reads the package's source files and
hashes the dozen that define kernels (a decorator line starting ``@njit``), a few milliseconds.

numba keeps the kernels of a source file in one of two places:

    the file's own ``__pycache__`` folder (the default), stamped by ``pe_mujoco/__pycache__/numba_sources.sha256``;
    with NUMBA_CACHE_DIR set (numba's ``config.CACHE_DIR``), ``<CACHE_DIR>/<folder name>_<sha1 of
    the folder's absolute path>/`` for the source folder (numba's UserProvidedCacheLocator), stamped
    by ``<CACHE_DIR>/pe_mujoco-<sha1 of the package path, 16 hex digits>.sources.sha256``.

Each place is checked against its own stamp, so a cache that was not in use when the sources
changed is still dropped the next time it is. (numba's last resort, a user-wide folder for a
read-only install, is left alone: such an install's sources cannot change.)
"""
from __future__ import annotations

import hashlib
import os
import re
from collections.abc import Iterator
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1]
STAMP = PACKAGE / "__pycache__" / "numba_sources.sha256"
KERNEL_DECORATOR = re.compile(rb"^[ \t]*@njit\b", re.MULTILINE)


def sources_digest() -> str:
    """sha256 of the path and text of every package file that defines a compiled kernel."""
    digest = hashlib.sha256()
    for path in sorted(PACKAGE.rglob("*.py")):
        text = path.read_bytes()
        if KERNEL_DECORATOR.search(text):
            digest.update(str(path.relative_to(PACKAGE)).encode() + b"\0" + text)
    return digest.hexdigest()


def numba_cache_dir() -> str:
    """numba's NUMBA_CACHE_DIR setting ("" when unset)."""
    from numba.core import config
    return config.CACHE_DIR or ""


def _source_folders() -> Iterator[Path]:
    """The package's folders, as numba may name them: numba hashes the folder of the path a module
    was imported by (``co_filename``), which a symlink can make differ from the resolved one."""
    imported = Path(os.path.abspath(__file__)).parents[1]
    for root in dict.fromkeys((PACKAGE, imported)):
        for folder in (root, *root.rglob("*")):
            if folder.is_dir() and "__pycache__" not in folder.relative_to(root).parts:
                yield folder


def user_cache_folder(cache_dir: str | os.PathLike, source_folder: Path) -> Path:
    """Where numba puts the kernels of the files in `source_folder` when NUMBA_CACHE_DIR is `cache_dir`
    (numba.core.caching.UserProvidedCacheLocator.get_suitable_cache_subpath)."""
    folder = os.path.abspath(source_folder)
    return Path(cache_dir) / f"{os.path.basename(folder)}_{hashlib.sha1(folder.encode()).hexdigest()}"


def user_cache_stamp(cache_dir: str | os.PathLike) -> Path:
    """The stamp of the package's kernels under NUMBA_CACHE_DIR = `cache_dir` (one per package location)."""
    return Path(cache_dir) / f"pe_mujoco-{hashlib.sha1(str(PACKAGE).encode()).hexdigest()[:16]}.sources.sha256"


def _caches() -> Iterator[tuple[Path, Iterator[Path]]]:
    """(stamp, the cached kernel files it covers) for each place numba may keep the package's kernels."""
    yield STAMP, PACKAGE.rglob("__pycache__/*.nb[ic]")
    cache_dir = numba_cache_dir()
    if cache_dir:
        yield user_cache_stamp(cache_dir), (path for folder in _source_folders()
                                            for path in user_cache_folder(cache_dir, folder).glob("*.nb[ic]"))


def _write(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    partial.write_text(text)
    os.replace(partial, path)


def invalidate_if_sources_changed() -> bool:
    """Remove the package's cached kernels (*.nbi, *.nbc) from each cache whose stamp differs from
    the kernel sources' digest; True if any was. A cache that cannot be written (a read-only
    install) is left alone."""
    digest = sources_digest()
    dropped = False
    for stamp, kernels in _caches():
        try:
            if stamp.is_file() and stamp.read_text() == digest:
                continue
            for path in kernels:
                path.unlink(missing_ok=True)
            _write(stamp, digest)
        except OSError:
            continue
        dropped = True
    return dropped
