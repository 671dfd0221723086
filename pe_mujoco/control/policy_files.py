"""Saved policies (lookup tables, fuzzy controllers) that `play`, `compare` and the adapters load.

A saved policy is one JSON file carrying a format version and the game parameters it was
trained with; loading one trained under other parameters warns.
"""
from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import numpy as np

from ..core.config import EVADER, ROLES, GameConfig, QLambdaConfig
from ..core.files import CorruptFileError, jsonable, read_json, write_json
from .fuzzy import N_PARAMS
from .policies import ClassicalPolicy, FuzzyPolicy, LookupTablePolicy, SharpTurnEvader

POLICY_FORMAT = "pe-mujoco-policy"
POLICY_FORMAT_VERSION = 1
BUILTIN_POLICIES = ("classical", "sharp-turn")


class PolicyFileError(ValueError):
    """A saved policy cannot be used: missing, corrupt, of another format, or for the other robot."""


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
    try:
        data = read_json(path)
    except CorruptFileError as error:            # a corrupt policy file is a policy that cannot be used
        raise PolicyFileError(str(error)) from None
    if not isinstance(data, dict) or data.get("format") != POLICY_FORMAT:
        raise PolicyFileError(f"{path} is not a pe-mujoco policy file")
    if data.get("format_version") != POLICY_FORMAT_VERSION:
        raise PolicyFileError(f"{path} has policy format version {data.get('format_version')!r}; this version reads {POLICY_FORMAT_VERSION}")
    if data.get("role") != ROLES[role]:
        raise PolicyFileError(f"{path} steers the {data.get('role')}, not the {ROLES[role]}")
    trained = data.get("game", {})
    current = dataclasses.asdict(game)
    differing = sorted(k for k in current if k in trained and jsonable(current[k]) != trained[k])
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


