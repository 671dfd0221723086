"""Policies trained with Stable-Baselines3 (``experiments/sb3_ppo.py``), as saved policy files of kind "sb3".

The file carries the actor of an SB3 MLP policy (its layers' weights, the activation), the
VecNormalize observation statistics and the adapter options it was trained with (observation
"absolute" or "relative", normalised actions or not), so playing it needs numpy only: neither
torch nor stable-baselines3. The deterministic action is the actor's mean, clipped to the action
space, as ``model.predict(..., deterministic=True)`` gives.
"""
from __future__ import annotations

import math

import numpy as np

from ..core.config import ROLES, GameConfig
from ..core.files import write_json

ACTIVATIONS = {"tanh": np.tanh, "relu": lambda x: np.maximum(x, 0.0), "identity": lambda x: x}
OBSERVATIONS = ("absolute", "relative")


def observation_vectors(obs, role: int, observation: str = "absolute") -> np.ndarray:
    """(B, 8) or (B, 4) learner observations of `role` from a batched game Observation, as the
    Gymnasium and PettingZoo adapters give them (absolute: delta, delta_rate, distance, x, y, theta,
    opponent x, y; relative: delta, delta_rate, distance, opponent heading minus own in [-pi, pi))."""
    poses = np.asarray(obs.poses, dtype=np.float64)
    columns = [obs.delta[:, role], obs.delta_rate[:, role], obs.distance]
    if observation == "absolute":
        columns += [poses[:, role, 0], poses[:, role, 1], poses[:, role, 2], poses[:, 1 - role, 0], poses[:, 1 - role, 1]]
    elif observation == "relative":
        columns.append((poses[:, 1 - role, 2] - poses[:, role, 2] + math.pi) % (2 * math.pi) - math.pi)
    else:
        raise ValueError(f"observation must be one of {list(OBSERVATIONS)}, got {observation!r}")
    return np.stack(columns, axis=1)


class SB3Policy:
    """Plays an exported SB3 actor: ``policy(observation) -> steering (B,)`` in rad."""

    name = "sb3"

    def __init__(self, role: int, layers, activation: str, game: GameConfig, *, observation: str = "absolute",
                 normalize_actions: bool = True, obs_mean=None, obs_var=None, obs_epsilon: float = 1e-8,
                 obs_clip: float = 10.0):
        if activation not in ACTIVATIONS:
            raise ValueError(f"activation must be one of {list(ACTIVATIONS)}, got {activation!r}")
        if observation not in OBSERVATIONS:
            raise ValueError(f"observation must be one of {list(OBSERVATIONS)}, got {observation!r}")
        self.role, self.observation, self.normalize_actions = role, observation, bool(normalize_actions)
        self.layers = [(np.asarray(w, dtype=np.float64), np.asarray(b, dtype=np.float64)) for w, b in layers]
        size = 8 if observation == "absolute" else 4
        for i, (w, b) in enumerate(self.layers):
            if w.ndim != 2 or b.shape != (w.shape[0],) or (i == 0 and w.shape[1] != size) or \
                    (i > 0 and w.shape[1] != self.layers[i - 1][0].shape[0]) or not np.isfinite(w).all():
                raise ValueError(f"layer {i} has inconsistent shapes {w.shape}, {b.shape} (observation size {size})")
        if self.layers[-1][0].shape[0] != 1:
            raise ValueError("the last layer must give one action (the steering)")
        self.activation = activation
        self.obs_mean = None if obs_mean is None else np.asarray(obs_mean, dtype=np.float64)
        self.obs_var = None if obs_var is None else np.asarray(obs_var, dtype=np.float64)
        self.obs_epsilon, self.obs_clip = float(obs_epsilon), float(obs_clip)
        self.steer_limit = game.steer_limits[role]

    def act(self, vectors: np.ndarray) -> np.ndarray:
        """(B, size) learner observations -> (B,) actions in the learner's action space (clipped)."""
        x = np.asarray(vectors, dtype=np.float64)
        if self.obs_mean is not None:
            x = np.clip((x - self.obs_mean) / np.sqrt(self.obs_var + self.obs_epsilon), -self.obs_clip, self.obs_clip)
        activation = ACTIVATIONS[self.activation]
        for w, b in self.layers[:-1]:
            x = activation(x @ w.T + b)
        w, b = self.layers[-1]
        action = (x @ w.T + b)[:, 0]
        bound = 1.0 if self.normalize_actions else self.steer_limit
        return np.clip(action, -bound, bound)

    def __call__(self, obs) -> np.ndarray:
        action = self.act(observation_vectors(obs, self.role, self.observation))
        return action * self.steer_limit if self.normalize_actions else action


def export_actor(model) -> tuple[list, str]:
    """(layers, activation) of an SB3 ActorCriticPolicy's deterministic actor (MLP, shared features = flatten)."""
    from torch import nn
    policy = model.policy
    layers, activation = [], "identity"
    for module in policy.mlp_extractor.policy_net:
        if isinstance(module, nn.Linear):
            layers.append((module.weight.detach().cpu().numpy(), module.bias.detach().cpu().numpy()))
        elif isinstance(module, nn.Tanh):
            activation = "tanh"
        elif isinstance(module, nn.ReLU):
            activation = "relu"
        else:
            raise ValueError(f"cannot export a policy network with a {type(module).__name__} layer (Linear, Tanh, ReLU only)")
    action_net = policy.action_net
    layers.append((action_net.weight.detach().cpu().numpy(), action_net.bias.detach().cpu().numpy()))
    return layers, activation


def save_sb3_policy(path, role: int, model, game: GameConfig, *, observation: str, normalize_actions: bool,
                    vec_normalize=None, technique: str = "ppo"):
    """Write an SB3 model's actor (and the VecNormalize observation statistics) as a policy file of kind "sb3"."""
    import dataclasses

    from .policy_files import POLICY_FORMAT, POLICY_FORMAT_VERSION
    layers, activation = export_actor(model)
    data = {"format": POLICY_FORMAT, "format_version": POLICY_FORMAT_VERSION, "kind": "sb3", "role": ROLES[role],
            "game": dataclasses.asdict(game), "technique": technique, "observation": observation,
            "normalize_actions": bool(normalize_actions), "activation": activation,
            "layers": [{"weight": w, "bias": b} for w, b in layers]}
    if vec_normalize is not None and vec_normalize.norm_obs:
        rms = vec_normalize.obs_rms
        data["obs_normalization"] = {"mean": rms.mean, "var": rms.var, "epsilon": float(vec_normalize.epsilon),
                                     "clip": float(vec_normalize.clip_obs)}
    return write_json(path, data)


def sb3_policy_from_data(data: dict, role: int, game: GameConfig) -> SB3Policy:
    """The SB3Policy of a loaded policy file's dict (kind "sb3"); KeyError/TypeError/ValueError when malformed."""
    norm = data.get("obs_normalization") or {}
    layers = [(layer["weight"], layer["bias"]) for layer in data["layers"]]
    return SB3Policy(role, layers, data["activation"], game, observation=data["observation"],
                     normalize_actions=data["normalize_actions"], obs_mean=norm.get("mean"), obs_var=norm.get("var"),
                     obs_epsilon=norm.get("epsilon", 1e-8), obs_clip=norm.get("clip", 10.0))


def load_sb3_policy(path, role: int, game: GameConfig) -> SB3Policy:
    """An SB3Policy from a policy file of kind "sb3" (``load_policy`` reads these too)."""
    from ..core.files import CorruptFileError, read_json
    from .policy_files import POLICY_FORMAT, PolicyFileError
    try:
        data = read_json(path)
    except CorruptFileError as error:
        raise PolicyFileError(str(error)) from None
    if not isinstance(data, dict) or data.get("format") != POLICY_FORMAT or data.get("kind") != "sb3":
        raise PolicyFileError(f"{path} is not a pe-mujoco policy file of kind 'sb3'")
    if data.get("role") != ROLES[role]:
        raise PolicyFileError(f"{path} steers the {data.get('role')}, not the {ROLES[role]}")
    try:
        return sb3_policy_from_data(data, role, game)
    except (KeyError, TypeError, ValueError) as error:
        raise PolicyFileError(f"{path} is incomplete or corrupt: {error}") from None


__all__ = ["load_sb3_policy", "SB3Policy", "observation_vectors", "save_sb3_policy", "sb3_policy_from_data"]
