"""Files: atomic writes, and saved policies (lookup tables, fuzzy controllers) that `play` loads.

A saved policy is one JSON file carrying a format version and the game parameters it was
trained with; loading one trained under other parameters warns.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import tempfile
import warnings
from pathlib import Path

import numpy as np

from .config import EVADER, ROLES, GameConfig, QLambdaConfig
from .fuzzy import N_PARAMS
from .policies import ClassicalPolicy, FuzzyPolicy, LookupTablePolicy, SharpTurnEvader

POLICY_FORMAT = "pe-mujoco-policy"
POLICY_FORMAT_VERSION = 1
BUILTIN_POLICIES = ("classical", "sharp-turn")


class PolicyFileError(ValueError):
    """A saved policy cannot be used: missing, corrupt, of another format, or for the other robot."""


class CorruptFileError(PolicyFileError):
    """A result or checkpoint file is truncated or corrupt."""


def _atomic_write(path: Path, write) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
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


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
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
    text = json.dumps(_jsonable(data), indent=2, allow_nan=False) + "\n"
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


# --- policies ------------------------------------------------------------------------------
def _policy_header(kind: str, role: int, game: GameConfig) -> dict:
    return {"format": POLICY_FORMAT, "format_version": POLICY_FORMAT_VERSION, "kind": kind,
            "role": ROLES[role], "game": dataclasses.asdict(game)}


def save_lookup_table(path, role: int, greedy_steering: np.ndarray, q_table: np.ndarray, game: GameConfig,
                      qlambda: QLambdaConfig) -> Path:
    data = _policy_header("lookup_table", role, game)
    data.update(qlambda=dataclasses.asdict(qlambda), greedy_steering=greedy_steering, q_table=q_table)
    return write_json(path, data)


def save_controller(path, role: int, params: np.ndarray, game: GameConfig, technique: str) -> Path:
    data = _policy_header("fuzzy", role, game)
    data.update(technique=technique, params=np.asarray(params).reshape(N_PARAMS))
    return write_json(path, data)


def load_policy(spec: str, role: int, game: GameConfig):
    """A policy for `role` from a name ('classical', 'sharp-turn') or a saved policy file."""
    if spec == "classical":
        return ClassicalPolicy(role, game)
    if spec == "sharp-turn":
        if role != EVADER:
            raise PolicyFileError("policy 'sharp-turn' is an evader strategy; the pursuer can be 'classical' or a saved file")
        return SharpTurnEvader(game)
    path = Path(spec)
    if not path.exists():
        raise PolicyFileError(f"unknown policy {spec!r}: expected one of {list(BUILTIN_POLICIES)} or a saved policy file")
    data = read_json(path)
    if not isinstance(data, dict) or data.get("format") != POLICY_FORMAT:
        raise PolicyFileError(f"{path} is not a pe-mujoco policy file")
    if data.get("format_version") != POLICY_FORMAT_VERSION:
        raise PolicyFileError(f"{path} has policy format version {data.get('format_version')!r}; this version reads {POLICY_FORMAT_VERSION}")
    if data.get("role") != ROLES[role]:
        raise PolicyFileError(f"{path} steers the {data.get('role')}, not the {ROLES[role]}")
    trained = data.get("game", {})
    current = dataclasses.asdict(game)
    differing = sorted(k for k in current if k in trained and _jsonable(current[k]) != trained[k])
    if differing:
        warnings.warn(f"{path} was trained with other game parameters ({', '.join(differing)})", stacklevel=2)
    try:
        if data["kind"] == "lookup_table":
            return LookupTablePolicy(role, np.asarray(data["greedy_steering"], dtype=float), QLambdaConfig(**data["qlambda"]))
        if data["kind"] == "fuzzy":
            params = np.asarray(data["params"], dtype=float)
            if params.shape != (N_PARAMS,) or not np.isfinite(params).all():
                raise PolicyFileError(f"{path}: params must be {N_PARAMS} finite numbers")
            return FuzzyPolicy(role, params, game)
    except (KeyError, TypeError, ValueError) as error:
        if isinstance(error, PolicyFileError):
            raise
        raise PolicyFileError(f"{path} is incomplete or corrupt: {error}") from None
    raise PolicyFileError(f"{path} has unknown policy kind {data.get('kind')!r}")


def policy_label(spec: str) -> str:
    return spec if spec in BUILTIN_POLICIES else Path(spec).stem


__all__ = ["CorruptFileError", "PolicyFileError", "load_policy", "policy_label", "read_json", "read_npz",
           "save_controller", "save_figure", "save_lookup_table", "write_json", "write_npz", "write_text"]
