"""Saved policies (lookup tables, fuzzy controllers, Stable-Baselines3 actors) that `play`,
`compare` and the adapters load: every policy file is written and read here, through one header
(:func:`_policy_header`) and one loader (:func:`load_policy`).

A saved policy is one JSON file carrying a format version and the game parameters it was
trained with; loading one trained under other parameters warns. Every field is checked on
loading: a malformed file (a "game" that is not an object, a sigma that is not > 0, a table of
the wrong length, non-finite numbers, an sb3 layer that is not a weight/bias pair...) is a
PolicyFileError naming the file and the field.

    kind            fields (besides the header's format, format_version, kind, role, game)
    lookup_table    qlambda, greedy_steering, q_table
    fuzzy           technique, params
    sb3             technique, observation, normalize_actions, activation, layers [{weight, bias}],
                    obs_normalization {mean, var, epsilon, clip} (optional)
"""
from __future__ import annotations

import dataclasses
import warnings
from pathlib import Path

import numpy as np

from ..core.config import EVADER, ROLES, ConfigError, GameConfig, QLambdaConfig
from ..core.errors import UserError
from ..core.files import CorruptFileError, jsonable, read_json, write_json
from .fuzzy import N_PARAMS, SIGMAS
from .policies import ClassicalPolicy, FuzzyPolicy, LookupTablePolicy, SharpTurnEvader
from .sb3_policy import ACTIVATIONS, OBSERVATION_SIZES, OBSERVATIONS, SB3Policy, export_actor
from .tabular import states_per_axis

POLICY_FORMAT = "pe-mujoco-policy"
POLICY_FORMAT_VERSION = 1
BUILTIN_POLICIES = ("classical", "sharp-turn")


class PolicyFileError(UserError, ValueError):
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


def save_sb3_policy(path, role: int, model, game: GameConfig, *, observation: str, normalize_actions: bool,
                    vec_normalize=None, technique: str = "ppo") -> Path:
    """Write an SB3 model's actor (and the VecNormalize observation statistics) as a policy file of kind "sb3"."""
    layers, activation = export_actor(model)
    data = _policy_header("sb3", role, game)
    data.update(technique=technique, observation=observation, normalize_actions=bool(normalize_actions),
                activation=activation, layers=[{"weight": w, "bias": b} for w, b in layers])
    if vec_normalize is not None and vec_normalize.norm_obs:
        rms = vec_normalize.obs_rms
        data["obs_normalization"] = {"mean": rms.mean, "var": rms.var, "epsilon": float(vec_normalize.epsilon),
                                     "clip": float(vec_normalize.clip_obs)}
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
    if path.is_dir():
        raise PolicyFileError(f"policy {spec!r} is a folder, not a policy file (a run's policies are "
                              f"{path / 'policies' / '<technique>_<role>.json'})")
    if path.exists() and not path.is_file():
        raise PolicyFileError(f"policy {spec!r} is not a regular file (a FIFO, socket or device): give a saved policy file")
    if path.is_symlink() and not path.exists():
        raise PolicyFileError(f"policy {spec!r} is a symbolic link to nothing (dangling, or a loop)")
    if not path.exists():
        if path.suffix or len(path.parts) > 1:             # it names a file: say that the file is missing
            raise PolicyFileError(f"no such file: {spec!r} (a policy is one of {list(BUILTIN_POLICIES)} or a saved "
                                  "policy file)")
        raise PolicyFileError(f"unknown policy {spec!r}: expected one of {list(BUILTIN_POLICIES)} or a saved policy file")
    try:
        data = read_json(path)
    except CorruptFileError as error:            # a corrupt policy file is a policy that cannot be used
        raise PolicyFileError(str(error)) from None
    if not isinstance(data, dict) or data.get("format") != POLICY_FORMAT:
        raise PolicyFileError(f"{path} is not a pe-mujoco policy file")
    if data.get("format_version") != POLICY_FORMAT_VERSION:
        raise PolicyFileError(f"{path} has policy format version {data.get('format_version')!r}; "
                              f"this version reads {POLICY_FORMAT_VERSION}")
    if data.get("role") != ROLES[role]:
        raise PolicyFileError(f"{path} steers the {data.get('role')}, not the {ROLES[role]}")
    trained = data.get("game", {})
    if not isinstance(trained, dict):
        raise PolicyFileError(f"{path}: \"game\" must be an object of game parameters, got {type(trained).__name__}")
    current = dataclasses.asdict(game)
    # a 1v1 controller steers each member of a team: the team's own fields are not the game it learned
    # (nor its starts: a team's formation)
    own = GameConfig.TEAM_FIELDS + (("pursuer_start", "eval_evader_start") if game.is_team else ())
    differing = sorted(k for k in current if k in trained and k not in own and jsonable(current[k]) != trained[k])
    if differing:
        warnings.warn(f"{path} was trained with other game parameters ({', '.join(differing)})", stacklevel=2)
    kind = data.get("kind")
    if kind == "lookup_table":
        return LookupTablePolicy(role, _steering_table(path, data, game.steer_limits[role]), _qlambda(path, data))
    if kind == "fuzzy":
        return FuzzyPolicy(role, _fuzzy_params(path, data), game)
    if kind == "sb3":                              # a Stable-Baselines3 actor exported by experiments/sb3_ppo.py
        return _sb3_policy(path, data, role, game)
    raise PolicyFileError(f"{path} has unknown policy kind {kind!r}")


def _numbers(path: Path, data: dict, name: str) -> np.ndarray:
    """A field holding a list of finite numbers, as floats."""
    if name not in data:
        raise PolicyFileError(f"{path} is incomplete: no {name!r}")
    value = data[name]
    if not isinstance(value, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value):
        raise PolicyFileError(f"{path}: {name!r} must be a list of numbers")
    array = np.asarray(value, dtype=float)
    if not np.isfinite(array).all():
        raise PolicyFileError(f"{path}: {name!r} must hold finite numbers")
    return array


def _qlambda(path: Path, data: dict) -> QLambdaConfig:
    settings = data.get("qlambda")
    if not isinstance(settings, dict):
        raise PolicyFileError(f"{path}: \"qlambda\" must be an object of Q(lambda) parameters")
    known = {f.name for f in dataclasses.fields(QLambdaConfig)}
    unknown = sorted(set(settings) - known)
    if unknown:
        raise PolicyFileError(f"{path}: unknown qlambda parameter(s) {unknown}")
    try:
        return QLambdaConfig(**settings)
    except ConfigError as error:
        raise PolicyFileError(f"{path}: {error}") from None
    except (TypeError, ValueError) as error:
        raise PolicyFileError(f"{path}: bad qlambda parameters: {error}") from None


def _steering_table(path: Path, data: dict, steer_limit: float) -> np.ndarray:
    """greedy_steering: one finite steering angle per state, within the robot's steering range."""
    steering = _numbers(path, data, "greedy_steering")
    expected = states_per_axis(_qlambda(path, data)) ** 2
    if steering.shape != (expected,):
        raise PolicyFileError(f"{path}: 'greedy_steering' must have one entry per state ({expected}), got {steering.size}")
    if np.abs(steering).max(initial=0.0) > steer_limit + 1e-9:
        raise PolicyFileError(f"{path}: 'greedy_steering' must be within the steering range +-{steer_limit:g} rad")
    return steering


def _fuzzy_params(path: Path, data: dict) -> np.ndarray:
    """params: N_PARAMS finite numbers whose sigmas are > 0 (a zero sigma divides by zero)."""
    params = _numbers(path, data, "params")
    if params.shape != (N_PARAMS,):
        raise PolicyFileError(f"{path}: params must be {N_PARAMS} finite numbers, got {params.size}")
    sigmas = params[SIGMAS]
    if not (sigmas > 1e-6).all():
        raise PolicyFileError(f"{path}: the membership widths (sigma, params[6:12]) must be > 0, got {sigmas.tolist()}")
    return params


def _choice(path: Path, data: dict, name: str, allowed) -> str:
    value = data.get(name)
    if value not in allowed:
        raise PolicyFileError(f"{path}: {name!r} must be one of {list(allowed)}, got {value!r}")
    return value


def _matrix(path: Path, value, field: str, ndim: int) -> np.ndarray:
    """A nested list of finite numbers of `ndim` dimensions (a layer's weight or bias)."""
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        array = None
    if array is None or array.ndim != ndim or not np.isfinite(array).all():
        raise PolicyFileError(f"{path}: {field} must be {'a matrix' if ndim == 2 else 'a list'} of finite numbers")
    return array


def _sb3_policy(path: Path, data: dict, role: int, game: GameConfig) -> SB3Policy:
    """The SB3Policy of a policy file of kind "sb3", every field checked."""
    observation = _choice(path, data, "observation", OBSERVATIONS)
    activation = _choice(path, data, "activation", tuple(ACTIVATIONS))
    normalize_actions = data.get("normalize_actions")
    if not isinstance(normalize_actions, bool):
        raise PolicyFileError(f"{path}: 'normalize_actions' must be true or false, got {normalize_actions!r}")
    layers = data.get("layers")
    if not isinstance(layers, list) or not layers:
        raise PolicyFileError(f"{path}: 'layers' must be a non-empty list of {{weight, bias}} objects")
    pairs = []
    for i, layer in enumerate(layers):
        if not isinstance(layer, dict) or set(layer) != {"weight", "bias"}:
            raise PolicyFileError(f"{path}: layers[{i}] must be an object with 'weight' and 'bias'")
        pairs.append((_matrix(path, layer["weight"], f"layers[{i}].weight", 2), _matrix(path, layer["bias"], f"layers[{i}].bias", 1)))
    norm = data.get("obs_normalization") or {}
    if not isinstance(norm, dict) or not set(norm) <= {"mean", "var", "epsilon", "clip"}:
        raise PolicyFileError(f"{path}: 'obs_normalization' must be an object of mean, var, epsilon, clip")
    statistics = {name: _matrix(path, norm[name], f"obs_normalization.{name}", 1) for name in ("mean", "var") if name in norm}
    if len(statistics) == 1:
        raise PolicyFileError(f"{path}: 'obs_normalization' needs both mean and var")
    inputs = OBSERVATION_SIZES[observation]
    for name, statistic in statistics.items():
        if statistic.shape != (inputs,):
            raise PolicyFileError(f"{path}: 'obs_normalization.{name}' must have one entry per observation ({inputs}), "
                                  f"got {statistic.size}")
    scalars = {}
    for name, default in (("epsilon", 1e-8), ("clip", 10.0)):
        value = norm.get(name, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
            raise PolicyFileError(f"{path}: 'obs_normalization.{name}' must be a positive number, got {value!r}")
        scalars[name] = float(value)
    try:
        return SB3Policy(role, pairs, activation, game, observation=observation, normalize_actions=normalize_actions,
                         obs_mean=statistics.get("mean"), obs_var=statistics.get("var"),
                         obs_epsilon=scalars["epsilon"], obs_clip=scalars["clip"])
    except ValueError as error:                  # shapes that do not chain, the wrong observation size
        raise PolicyFileError(f"{path}: {error}") from None


def policy_label(spec: str) -> str:
    return spec if spec in BUILTIN_POLICIES else Path(spec).stem


