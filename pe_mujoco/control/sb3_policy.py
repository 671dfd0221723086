"""Policies trained with Stable-Baselines3 (``experiments/sb3_ppo.py``), played with numpy.

Saved as policy files of kind "sb3" (written and read by :mod:`pe_mujoco.control.policy_files`).

The file carries the actor of an SB3 MLP policy (its layers' weights, the activation), the
VecNormalize observation statistics and the adapter options it was trained with (observation
"absolute" or "relative", normalised actions or not), so playing it needs numpy only: neither
torch nor stable-baselines3. The deterministic action is the actor's mean, clipped to the action
space, as ``model.predict(..., deterministic=True)`` gives.
"""
from __future__ import annotations

import math

import numpy as np

from ..core.config import GameConfig

ACTIVATIONS = {"tanh": np.tanh, "relu": lambda x: np.maximum(x, 0.0), "identity": lambda x: x}
OBSERVATION_SIZES = {"absolute": 8, "relative": 4}       # inputs of the learner's observation vector
OBSERVATIONS = tuple(OBSERVATION_SIZES)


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
        size = OBSERVATION_SIZES[observation]
        for i, (w, b) in enumerate(self.layers):
            if w.ndim != 2 or b.shape != (w.shape[0],) or (i == 0 and w.shape[1] != size) or \
                    (i > 0 and w.shape[1] != self.layers[i - 1][0].shape[0]) or not np.isfinite(w).all():
                raise ValueError(f"'layers'[{i}] has inconsistent shapes {w.shape}, {b.shape} (observation size {size})")
        if self.layers[-1][0].shape[0] != 1:
            raise ValueError("the last of 'layers' must give one action (the steering)")
        self.activation = activation
        self.obs_mean = None if obs_mean is None else np.asarray(obs_mean, dtype=np.float64)
        self.obs_var = None if obs_var is None else np.asarray(obs_var, dtype=np.float64)
        for name, statistic in (("obs_mean", self.obs_mean), ("obs_var", self.obs_var)):
            if statistic is not None and statistic.shape != (size,):
                raise ValueError(f"{name} must have one entry per observation ({size}), got shape {statistic.shape}")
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


__all__ = ["ACTIVATIONS", "OBSERVATION_SIZES", "OBSERVATIONS", "SB3Policy", "export_actor", "observation_vectors"]
