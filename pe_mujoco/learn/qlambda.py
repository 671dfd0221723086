"""Phase 1 of QLBGFC: Q(lambda)-learning with replacing traces (Algorithm 1, eq. 12-15).

:func:`train` (at the end) is Algorithm 1, step by step. The compiled kernels underneath it:
:func:`epsilon_greedy` (eq. 9-10), :func:`learn_step` (eq. 13-15), and :func:`fused_episode`
(steps 4c-4f as one compiled loop).

Both robots learn at once in the same games. Per robot:
    state   s = (delta, delta_rate), each clipped to [-1, 1] and discretised by 0.2 -> 11 x 11 = 121
    action  steering by 0.1 -> 11 (pursuer, [-0.5, 0.5]) or 21 (evader, [-1, 1])
    episode i: alpha = 1/i (eq. 21), epsilon = 0.2 - 0.2 i / episodes (eq. 22), first actions random

Ablations (documented, not defaults): qlambda.alpha_schedule = "play" takes alpha = 1/t at the
t-th play counted over all episodes so far (t >= 1) instead of 1/i per episode; game.reward =
"difference" learns from the difference of successive eq. (8) values (the period's rules,
:mod:`pe_mujoco.core.period`). Both ways of running an episode implement both.

Replacing traces (eq. 14) decay by gamma*lambda = 0.24 per play, so only the last ~26 visited
states carry a trace above 1e-16. The traces are kept as that short list instead of a dense
121 x A table: the update of eq. (15) is then the same to float64 rounding and ~100x cheaper.
Traces are reset at the start of every episode (Sutton & Barto's Q(lambda)).

An episode runs one of two ways, which share everything but the loop itself: a plain loop over
the batched game (B = 1) for any simulator (physics), and the fused numba loop for simulators
with compiled kernels (kinematic). Both play each period by the period's rules of
:mod:`pe_mujoco.core.period`, learn with the same kernels in the same order (state_index,
epsilon_greedy, learn_step, robot by robot), and consume the same pre-drawn random numbers, so
they give identical tables (a test checks it bit for bit).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from ..control.fused import game_period
from ..control.tabular import (  # noqa: F401
    action_values,
    greedy_actions,
    state_centers,
    state_index,
    state_indices,
    states_per_axis,
)
from ..core.config import EVADER, PURSUER, GameConfig, PhysicsConfig, QLambdaConfig
from ..core.game import BatchedGame
from ..core.period import start_rules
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
    return min(n_states, math.ceil(math.log(config.trace_floor) / math.log(decay)) + 2)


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
    episode_failed: np.ndarray | None = None   # (episodes,) bool: the world failed (physics); ended there

    def __post_init__(self) -> None:
        if self.episode_failed is None:
            self.episode_failed = np.zeros(len(self.episode_captured), dtype=bool)

    @property
    def capture_rate(self) -> float:
        """Share of the episodes played to an outcome that ended in capture (failed episodes apart)."""
        played = ~self.episode_failed
        return float(self.episode_captured[played].mean()) if played.any() else float("nan")

    def arrays(self) -> dict:
        return {"q_pursuer": self.q_tables[PURSUER], "q_evader": self.q_tables[EVADER],
                "visits_pursuer": self.visits[PURSUER], "visits_evader": self.visits[EVADER],
                "q_norm": self.q_norm, "q_min": self.q_min, "q_max": self.q_max,
                "episode_plays": self.episode_plays, "episode_captured": self.episode_captured,
                "episode_failed": self.episode_failed}

    @classmethod
    def from_arrays(cls, arrays: dict, config: QLambdaConfig, game: GameConfig) -> QLambdaResult:
        actions = [action_values(limit, config.action_step) for limit in game.steer_limits]
        return cls([arrays["q_pursuer"], arrays["q_evader"]], actions, [arrays["visits_pursuer"], arrays["visits_evader"]],
                    arrays["q_norm"], arrays["q_min"], arrays["q_max"], arrays["episode_plays"],
                    arrays["episode_captured"], config, arrays.get("episode_failed"))

    def role_columns(self) -> list[int]:
        """[pursuer, evader]: the columns of q_norm, q_min and q_max of each role."""
        return [PURSUER, EVADER]

    def role_q_table(self, role: int, member: int = 0) -> np.ndarray:
        """The Q table of `role` (as the team learner's, whose members may each have one)."""
        return self.q_tables[role]

    def lookup_table(self, role: int) -> dict:
        """Algorithm 1 steps 7-8: each state's greedy action, and whether the state was visited."""
        index = greedy_actions(self.q_tables[role], self.actions[role])
        return {"states": state_centers(self.config), "action": self.actions[role][index],
                "visited": self.visits[role] > 0}


@njit(cache=True)
def play_alpha(t):
    """qlambda.alpha_schedule = "play": alpha = 1/t at the t-th play over all episodes (t >= 1)."""
    return 1.0 / t


@njit(cache=True)
def fused_episode(sim_params, rules, poses, qp, tsp, tap, tvp, ncp, vp, qe, tse, tae, tve, nce, ve,
                  actions_p, actions_e, first_p, first_e, draws, alpha, alpha_per_play, plays_before, epsilon,
                  discount, trace_decay, trace_floor, state_limit, state_step, per_axis):
    """Algorithm 1 steps 4c-4f for one episode (game 0 of poses (1, 2, 3)), simulator and learners
    in one compiled loop: the plain loop of :func:`train` line for line, on the same kernels
    (start_rules; game_period = the simulator's kernel + period_rules; state_index, epsilon_greedy,
    learn_step). The learning rate is `alpha`, or with alpha_per_play 1/t at the t-th play overall
    (plays_before: the plays of the earlier episodes).
    Returns (plays, captured)."""
    game = np.int64(0)                        # game 0, as an int64 (a literal 0 would compile the kernels anew)
    delta_p, delta_e, distance, captured = start_rules(poses, game, rules)             # step 4c
    if captured:
        return 0, True
    eq8 = 0.0                                              # the previous eq. (8) value: 0 at a start
    sp = state_index(delta_p, 0.0, state_limit, state_step, per_axis)
    se = state_index(delta_e, 0.0, state_limit, state_step, per_axis)
    ap, ae = first_p, first_e                                                             # step 4d
    for play in range(draws.shape[0]):                                                    # step 4e
        # take a_t for T; i) receive r_{t+1} (eq. 8) and the new (delta, delta_rate) by the period's rules
        delta_p, delta_e, rate_p, rate_e, distance, reward, eq8, captured, _ = game_period(
            sim_params, rules, poses, game, actions_p[ap], actions_e[ae], delta_p, delta_e, distance, eq8, play)
        rate = play_alpha(plays_before + play + 1) if alpha_per_play else alpha
        # the pursuer: ii) observe s_{t+1}; iii) select a_{t+1} (eq. 9); iv-v) traces and Q (eq. 13-15)
        next_sp = state_index(delta_p, rate_p, state_limit, state_step, per_axis)
        next_ap = epsilon_greedy(qp, next_sp, epsilon, draws[play, PURSUER, 0], draws[play, PURSUER, 1])
        learn_step(qp, tsp, tap, tvp, ncp, vp, sp, ap, reward, next_sp, captured, rate, discount,
                   trace_decay, trace_floor)
        # the evader, the same with r_e = -r_p
        next_se = state_index(delta_e, rate_e, state_limit, state_step, per_axis)
        next_ae = epsilon_greedy(qe, next_se, epsilon, draws[play, EVADER, 0], draws[play, EVADER, 1])
        learn_step(qe, tse, tae, tve, nce, ve, se, ae, -reward, next_se, captured, rate, discount,
                   trace_decay, trace_floor)
        if captured:                                                                      # step 4f
            return play + 1, True
        sp, ap, se, ae = next_sp, next_ap, next_se, next_ae
    return draws.shape[0], False


def train(game_config: GameConfig, config: QLambdaConfig, rng: np.random.Generator, *, mode: str = "kinematic",
          physics: PhysicsConfig | None = None, fused: bool | None = None, quiet: bool = True) -> QLambdaResult:
    """Algorithm 1 for both robots at once; returns their tables and the per-episode history (Fig. 9, 10).

    fused=None uses the compiled episode loop when the simulator provides a numba kernel.
    """
    game = BatchedGame(game_config, 1, mode, physics)
    has_kernels = getattr(game.simulator, "fused_kernels", False)
    if fused is None:
        fused = has_kernels
    if fused and not has_kernels:
        raise ValueError(f"fused=True needs a simulator with compiled kernels; {mode} mode has none")
    # Algorithm 1 step 1: discretise the states (delta, delta_rate) -> 11 x 11 = 121 and the actions
    # (steering by 0.1 -> 11 pursuer, 21 evader)
    per_axis = states_per_axis(config)
    n_states = per_axis ** 2
    # steps 2-3: Q = 0 and e = 0 (the traces as a short list, see the module docstring)
    agents = [TabularAgent(action_values(limit, config.action_step), n_states, trace_capacity(config, n_states))
              for limit in game_config.steer_limits]
    pursuer, evader = agents
    history = {key: np.zeros((config.episodes, 2)) for key in ("q_norm", "q_min", "q_max")}
    plays = np.zeros(config.episodes, dtype=np.int64)
    captured = np.zeros(config.episodes, dtype=bool)
    failed = np.zeros(config.episodes, dtype=bool)          # episodes whose world failed (physics), ended there
    per_play = config.alpha_schedule == "play"
    total_plays = 0                                        # plays of the earlier episodes (alpha_schedule "play")
    try:
        # Algorithm 1 step 4: for each episode
        for episode in progress_bar(range(config.episodes), desc="phase 1: Q(lambda)", quiet=quiet):
            i = episode + 1
            alpha = 1.0 / i                                 # eq. (21); alpha_schedule "play": 1/t per play, below
            epsilon = config.epsilon_start - config.epsilon_start * i / config.episodes    # eq. (22)
            for agent in agents:
                agent.clear_traces()                           # e = 0 at the start of every episode
            # step 4a-4b: the pursuer at its start (0, 0), the evader at a random position
            start = game.random_evader_starts(rng, 1)[0]
            # step 4d: random first actions; step 4e iii: each play's epsilon-greedy draws, drawn up
            # front so that both ways of running the episode consume the same random numbers
            first = [int(rng.integers(len(agent.actions))) for agent in agents]
            draws = rng.random((config.max_plays, 2, 2))        # (play, robot, [explore, action])
            if fused:
                # steps 4c-4f in one compiled loop, the loop below line for line
                plays[episode], captured[episode] = fused_episode(
                    game.simulator.params, game.rules, game.start_poses(start[None, :]),
                    pursuer.q_table, pursuer.trace_state, pursuer.trace_action, pursuer.trace_value,
                    pursuer.trace_count, pursuer.visits,
                    evader.q_table, evader.trace_state, evader.trace_action, evader.trace_value,
                    evader.trace_count, evader.visits,
                    pursuer.actions, evader.actions, first[PURSUER], first[EVADER], draws, alpha, per_play,
                    total_plays, epsilon, config.discount, config.trace_decay, config.trace_floor, config.state_limit,
                    config.state_step, per_axis)
            else:
                # step 4c: s_t = (delta, delta_rate = 0) by eq. (16); a start within the capture
                # radius ends the episode at once
                obs = game.reset(start[None, :], max_plays=config.max_plays)
                states = [state_index(obs.delta[0, r], obs.delta_rate[0, r], config.state_limit,
                                      config.state_step, per_axis) for r in (PURSUER, EVADER)]
                actions = first                                                             # step 4d
                captured[episode] = game.captured[0]
                steering = np.zeros((1, 2))          # the actions' steering: finite and within the limits
                while not game.done[0]:                                                     # step 4e: each play
                    # take a_t for T; i) receive r_{t+1} (eq. 8) and the new (delta, delta_rate)
                    play = plays[episode]
                    rate = float(play_alpha(total_plays + play + 1)) if per_play else alpha
                    steering[0, PURSUER], steering[0, EVADER] = pursuer.actions[actions[PURSUER]], evader.actions[actions[EVADER]]
                    if game.advance_checked(steering) is not None:   # a diverged world is no transition to learn from
                        failed[episode] = True
                        break
                    caught = bool(game.captured_now[0])
                    for r, agent in enumerate(agents):
                        # ii) observe s_{t+1}; iii) select a_{t+1} (eq. 9); iv-v) traces and Q (eq. 13-15)
                        next_state = state_index(game.delta[0, r], game.delta_rate[0, r],
                                                 config.state_limit, config.state_step, per_axis)
                        next_action = epsilon_greedy(agent.q_table, next_state, epsilon, draws[play, r, 0],
                                                     draws[play, r, 1])
                        agent.learn(states[r], actions[r], game.last_reward[0, r], next_state, caught, rate, config)
                        states[r], actions[r] = next_state, next_action
                    plays[episode] += 1
                    captured[episode] = caught
                # step 4f: the episode ends at capture, after max_plays, or at a physics failure
            total_plays += int(plays[episode])
            for r, agent in enumerate(agents):
                history["q_norm"][episode, r] = np.abs(agent.q_table).sum()                 # eq. (25)
                history["q_min"][episode, r] = agent.q_table.min()
                history["q_max"][episode, r] = agent.q_table.max()
    finally:
        game.close()
    # steps 6-8 (Q* and its greedy lookup table): QLambdaResult.lookup_table
    return QLambdaResult([a.q_table for a in agents], [a.actions for a in agents], [a.visits for a in agents],
                         history["q_norm"], history["q_min"], history["q_max"], plays, captured, config, failed)
