"""Phase 1 of QLBGFC: Q(lambda)-learning with replacing traces (Algorithm 1, eq. 12-15).

Both robots learn at once in the same games. Per robot:
    state   s = (delta, delta_rate), each clipped to [-1, 1] and discretised by 0.2 -> 11 x 11 = 121
    action  steering by 0.1 -> 11 (pursuer, [-0.5, 0.5]) or 21 (evader, [-1, 1])
    episode i: alpha = 1/i (eq. 21), epsilon = 0.2 - 0.2 i / episodes (eq. 22), first actions random

Replacing traces (eq. 14) decay by gamma*lambda = 0.24 per play, so only the last ~26 visited
states carry a trace above 1e-16. The traces are kept as that short list instead of a dense
121 x A table: the update of eq. (15) is then the same to float64 rounding and ~100x cheaper.
Traces are reset at the start of every episode (Sutton & Barto's Q(lambda)).

Two drivers share the update kernels: a fused numba loop for simulators with compiled kernels
(kinematic), and a plain loop over the batched game (B = 1) for any simulator (physics).
Both consume the same pre-drawn random numbers, so they give identical tables.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from ..control.fused import game_period
from ..control.tabular import (action_values, greedy_actions, state_centers, state_index, state_indices,
                               states_per_axis)
from ..core.config import EVADER, PURSUER, GameConfig, PhysicsConfig, QLambdaConfig
from ..core.game import BatchedGame
from ..core.geometry import line_of_sight_errors
from ..core.progress import progress_bar


# --- the update kernels (one robot) ------------------------------------------------------
@njit(cache=True)
def epsilon_greedy(q_table, state, epsilon, explore_draw, action_draw):
    """eq. (9): a random action with probability epsilon, else argmax (eq. 10), ties at random."""
    n_actions = q_table.shape[1]
    if explore_draw < epsilon:
        return min(int(action_draw * n_actions), n_actions - 1)
    best = q_table[state, 0]
    for a in range(1, n_actions):
        best = max(best, q_table[state, a])
    ties = 0
    for a in range(n_actions):
        if q_table[state, a] == best:
            ties += 1
    pick = min(int(action_draw * ties), ties - 1)
    for a in range(n_actions):
        if q_table[state, a] == best:
            if pick == 0:
                return a
            pick -= 1
    return 0


@njit(cache=True)
def learn_step(q_table, trace_state, trace_action, trace_value, trace_count, visits,
               state, action, reward, next_state, terminal, alpha, discount, trace_decay, trace_floor):
    """One play of Algorithm 1 step 4e for one robot: traces by eq. (14), TD error by eq. (13),
    update of eq. (15) over every traced state-action pair."""
    decay = discount * trace_decay
    kept = 0
    for k in range(trace_count[0]):                      # eq. (14): lambda*gamma*e for s != s_t
        value = trace_value[k] * decay
        if trace_state[k] != state and value >= trace_floor:
            trace_state[kept] = trace_state[k]
            trace_action[kept] = trace_action[k]
            trace_value[kept] = value
            kept += 1
    trace_state[kept] = state                            # e(s_t, a_t) = 1, e(s_t, a != a_t) = 0
    trace_action[kept] = action
    trace_value[kept] = 1.0
    trace_count[0] = kept + 1
    visits[state] += 1
    target = reward
    if not terminal:
        best_next = q_table[next_state, 0]
        for a in range(1, q_table.shape[1]):
            best_next = max(best_next, q_table[next_state, a])
        target += discount * best_next
    td_error = target - q_table[state, action]           # eq. (13)
    for k in range(trace_count[0]):                      # eq. (15)
        q_table[trace_state[k], trace_action[k]] += alpha * trace_value[k] * td_error


# --- the learner -------------------------------------------------------------------------
@dataclass
class TabularAgent:
    """One robot's Q table, its replacing traces (as a short list) and its visit counts."""

    actions: np.ndarray
    n_states: int
    trace_capacity: int
    q_table: np.ndarray = field(init=False)
    visits: np.ndarray = field(init=False)
    trace_state: np.ndarray = field(init=False)
    trace_action: np.ndarray = field(init=False)
    trace_value: np.ndarray = field(init=False)
    trace_count: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.q_table = np.zeros((self.n_states, len(self.actions)))       # Algorithm 1 step 2
        self.visits = np.zeros(self.n_states, dtype=np.int64)
        self.trace_state = np.zeros(self.trace_capacity, dtype=np.int64)
        self.trace_action = np.zeros(self.trace_capacity, dtype=np.int64)
        self.trace_value = np.zeros(self.trace_capacity)
        self.trace_count = np.zeros(1, dtype=np.int64)

    def clear_traces(self) -> None:                                       # Algorithm 1 step 3
        self.trace_count[0] = 0

    def learn(self, state, action, reward, next_state, terminal, alpha, config: QLambdaConfig) -> None:
        learn_step(self.q_table, self.trace_state, self.trace_action, self.trace_value, self.trace_count,
                   self.visits, state, action, reward, next_state, terminal, alpha,
                   config.discount, config.trace_decay, config.trace_floor)


def trace_capacity(config: QLambdaConfig, n_states: int) -> int:
    decay = config.discount * config.trace_decay
    if decay <= 0.0:
        return 1
    if decay >= 1.0:
        return n_states
    return min(n_states, int(math.ceil(math.log(config.trace_floor) / math.log(decay))) + 2)


@dataclass
class QLambdaResult:
    q_tables: list[np.ndarray]          # [pursuer (121, 11), evader (121, 21)]
    actions: list[np.ndarray]           # steering value of each action index
    visits: list[np.ndarray]            # (121,) visits per state
    q_norm: np.ndarray                  # (episodes, 2) ||Q||_1 after each episode, eq. (25)
    q_min: np.ndarray                   # (episodes, 2)
    q_max: np.ndarray                   # (episodes, 2)
    episode_plays: np.ndarray           # (episodes,)
    episode_captured: np.ndarray        # (episodes,) bool
    config: QLambdaConfig

    def arrays(self) -> dict:
        return {"q_pursuer": self.q_tables[PURSUER], "q_evader": self.q_tables[EVADER],
                "visits_pursuer": self.visits[PURSUER], "visits_evader": self.visits[EVADER],
                "q_norm": self.q_norm, "q_min": self.q_min, "q_max": self.q_max,
                "episode_plays": self.episode_plays, "episode_captured": self.episode_captured}

    @classmethod
    def from_arrays(cls, arrays: dict, config: QLambdaConfig, game: GameConfig) -> "QLambdaResult":
        actions = [action_values(limit, config.action_step) for limit in game.steer_limits]
        return cls([arrays["q_pursuer"], arrays["q_evader"]], actions, [arrays["visits_pursuer"], arrays["visits_evader"]],
                    arrays["q_norm"], arrays["q_min"], arrays["q_max"], arrays["episode_plays"],
                    arrays["episode_captured"], config)

    def lookup_table(self, role: int) -> dict:
        """Algorithm 1 steps 7-8: each state's greedy action, and whether the state was visited."""
        index = greedy_actions(self.q_tables[role], self.actions[role])
        return {"states": state_centers(self.config), "action": self.actions[role][index],
                "visited": self.visits[role] > 0}


@njit(cache=True)
def _fused_episode(sim_params, poses, qp, tsp, tap, tvp, ncp, vp, qe, tse, tae, tve, nce, ve,
                   draws, first_actions, actions_p, actions_e, alpha, epsilon, discount, trace_decay,
                   trace_floor, limit, step, per_axis, control_period, capture_radius, max_closing):
    """Algorithm 1 step 4 for one episode, simulator and learners in one compiled loop.

    Mirrors BatchedGame.step (B = 1) and the plain driver below; a test checks they agree.
    """
    dp, de, distance = line_of_sight_errors(poses[0, 0, 0], poses[0, 0, 1], poses[0, 0, 2],
                                            poses[0, 1, 0], poses[0, 1, 1], poses[0, 1, 2])
    if distance <= capture_radius:
        return 0, True
    sp = state_index(dp, 0.0, limit, step, per_axis)
    se = state_index(de, 0.0, limit, step, per_axis)
    ap, ae = first_actions[0], first_actions[1]
    for play in range(draws.shape[0]):
        ndp, nde, rate_p, rate_e, new_distance, reward, fraction = game_period(
            sim_params, poses, 0, actions_p[ap], actions_e[ae], dp, de, distance,
            control_period, capture_radius, max_closing)
        captured = fraction >= 0.0
        nsp = state_index(ndp, rate_p, limit, step, per_axis)
        nse = state_index(nde, rate_e, limit, step, per_axis)
        nap = epsilon_greedy(qp, nsp, epsilon, draws[play, 0, 0], draws[play, 0, 1])
        nae = epsilon_greedy(qe, nse, epsilon, draws[play, 1, 0], draws[play, 1, 1])
        learn_step(qp, tsp, tap, tvp, ncp, vp, sp, ap, reward, nsp, captured, alpha, discount, trace_decay, trace_floor)
        learn_step(qe, tse, tae, tve, nce, ve, se, ae, -reward, nse, captured, alpha, discount, trace_decay, trace_floor)
        if captured:
            return play + 1, True
        sp, se, ap, ae, dp, de, distance = nsp, nse, nap, nae, ndp, nde, new_distance
    return draws.shape[0], False


def _plain_episode(game: BatchedGame, agents, start, draws, first_actions, alpha, epsilon, config: QLambdaConfig):
    """Algorithm 1 step 4 for one episode through the batched game interface (B = 1)."""
    obs = game.reset(start[None, :], max_plays=draws.shape[0])
    if game.done[0]:
        return 0, True
    states = state_indices(obs.delta[0], obs.delta_rate[0], config)
    actions = list(first_actions)
    for play in range(draws.shape[0]):
        result = game.step([agents[PURSUER].actions[actions[PURSUER]]], [agents[EVADER].actions[actions[EVADER]]])
        captured = bool(result.captured[0])
        next_states = state_indices(result.observation.delta[0], result.observation.delta_rate[0], config)
        next_actions = [epsilon_greedy(agents[r].q_table, next_states[r], epsilon, draws[play, r, 0], draws[play, r, 1])
                        for r in (PURSUER, EVADER)]
        for r in (PURSUER, EVADER):
            agents[r].learn(states[r], actions[r], result.reward[0, r], next_states[r], captured, alpha, config)
        if captured:
            return play + 1, True
        if result.done[0]:                      # out of plays, or a physics failure
            return play + 1, False
        states, actions = next_states, next_actions
    return draws.shape[0], False


def train(game_config: GameConfig, config: QLambdaConfig, rng: np.random.Generator, *, mode: str = "kinematic",
          physics: PhysicsConfig | None = None, fused: bool | None = None, quiet: bool = True) -> QLambdaResult:
    """Run Algorithm 1 for both robots; return their tables and the per-episode history (Fig. 9, 10).

    fused=None uses the compiled loop when the simulator provides a numba kernel.
    """
    game = BatchedGame(game_config, 1, mode, physics)
    has_kernels = getattr(game.simulator, "fused_kernels", False)
    if fused is None:
        fused = has_kernels
    if fused and not has_kernels:
        raise ValueError(f"fused=True needs a simulator with compiled kernels; {mode} mode has none")
    n_states = states_per_axis(config) ** 2
    capacity = trace_capacity(config, n_states)
    agents = [TabularAgent(action_values(limit, config.action_step), n_states, capacity)
              for limit in game_config.steer_limits]
    history = {key: np.zeros((config.episodes, 2)) for key in ("q_norm", "q_min", "q_max")}
    plays = np.zeros(config.episodes, dtype=np.int64)
    captured = np.zeros(config.episodes, dtype=bool)
    per_axis = states_per_axis(config)
    try:
        for episode in progress_bar(range(config.episodes), desc="phase 1: Q(lambda)", quiet=quiet):
            i = episode + 1
            alpha = 1.0 / i                                                   # eq. (21)
            epsilon = config.epsilon_start - config.epsilon_start * i / config.episodes   # eq. (22)
            start = game.random_evader_starts(rng, 1)[0]                      # Algorithm 1 step 4b
            first_actions = np.array([rng.integers(len(a.actions)) for a in agents])   # step 4d
            draws = rng.random((config.max_plays, 2, 2))
            for agent in agents:
                agent.clear_traces()
            if fused:
                poses = game.start_poses(start[None, :])
                p, e = agents
                plays[episode], captured[episode] = _fused_episode(
                    game.simulator.params, poses,
                    p.q_table, p.trace_state, p.trace_action, p.trace_value, p.trace_count, p.visits,
                    e.q_table, e.trace_state, e.trace_action, e.trace_value, e.trace_count, e.visits,
                    draws, first_actions, p.actions, e.actions, alpha, epsilon, config.discount,
                    config.trace_decay, config.trace_floor, config.state_limit, config.state_step, per_axis,
                    game_config.control_period, game_config.capture_radius, game_config.max_closing_distance)
            else:
                plays[episode], captured[episode] = _plain_episode(game, agents, start, draws, first_actions,
                                                                   alpha, epsilon, config)
            for r, agent in enumerate(agents):
                history["q_norm"][episode, r] = np.abs(agent.q_table).sum()    # eq. (25)
                history["q_min"][episode, r] = agent.q_table.min()
                history["q_max"][episode, r] = agent.q_table.max()
    finally:
        game.close()
    return QLambdaResult([a.q_table for a in agents], [a.actions for a in agents], [a.visits for a in agents],
                         history["q_norm"], history["q_min"], history["q_max"], plays, captured, config)
