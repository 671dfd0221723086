"""Files: atomic writes (a temporary file, then a rename) and reads that turn a truncated or
corrupt file into a clear :class:`CorruptFileError`. No knowledge of what the files hold."""
from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from .errors import CorruptFileError


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _atomic_write(path: Path, write) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        os.fchmod(handle, 0o666 & ~_umask())          # mkstemp makes 0600; a file should honour the umask
        with os.fdopen(handle, "wb") as stream:
            write(stream)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temporary, path)
    except BaseException:
        if os.path.exists(temporary):
            os.unlink(temporary)
        raise
    return path


def jsonable(value):
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        value = float(value)
        return value if math.isfinite(value) else None
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def write_json(path, data) -> Path:
    """Write JSON atomically (temporary file, then rename); NaN and inf become null."""
    text = json.dumps(jsonable(data), indent=2, allow_nan=False) + "\n"
    return _atomic_write(Path(path), lambda stream: stream.write(text.encode()))


def write_npz(path, **arrays) -> Path:
    return _atomic_write(Path(path), lambda stream: np.savez(stream, **arrays))


def save_figure(figure, path) -> Path:
    """Save a matplotlib figure as PNG atomically."""
    return _atomic_write(Path(path), lambda stream: figure.savefig(stream, format="png", dpi=120))


def write_text(path, text: str) -> Path:
    return _atomic_write(Path(path), lambda stream: stream.write(text.encode()))


def read_json(path) -> dict:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such file: {path}")
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise CorruptFileError(f"{path} is not valid JSON (truncated or corrupt?): {error}") from None


def read_npz(path) -> dict:
    """All arrays of an .npz file, loaded now; a truncated or corrupt file is a CorruptFileError."""
    import zipfile
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such file: {path}")
    try:
        with np.load(path, allow_pickle=False) as data:
            return {key: data[key] for key in data.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, KeyError) as error:
        raise CorruptFileError(f"{path} is not a readable .npz file (truncated or corrupt?): {error}") from None



__all__ = ["CorruptFileError", "jsonable", "read_json", "read_npz", "save_figure", "write_json", "write_npz", "write_text"]
