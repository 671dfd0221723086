"""Algorithm 1 for teams: Q(lambda)-learning with replacing traces in n-versus-m games (eq. 12-15).

Every robot learns at once in the same team games, each from its own transitions: its state
s = (delta, delta_rate) toward its assigned opponent (the team rules of :mod:`pe_mujoco.core.team_rules`),
its action, its reward (eq. 8 on its pair) and its next state. Tables (qlambda.sharing):

    team    one table per role, shared by the team: every member's transition updates it, each
            member with its own replacing trace (eq. 14) over the shared table (the default);
    robot   one table per robot.

The alpha and epsilon schedules are the 1v1 ones (eq. 21, 22). Within a period the robots learn
in their order [pursuers..., evaders...], each seeing the updates of the ones before. A robot's
transition is terminal when the game ends by capture (game.end) or, for an evader, when it is
caught; a caught evader learns no more. At n = m = 1 this is :func:`pe_mujoco.learn.qlambda.train`
operation for operation and draw for draw (a test checks the tables bit for bit).

An episode runs one of two ways: a plain loop over the team game (B = 1) for either simulator, and
a compiled loop (:func:`team_episode`) for the kinematic one, on the same kernels in the same order
with the same pre-drawn random numbers (tested bit for bit).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..control.tabular import action_values, greedy_actions, state_centers, state_index, states_per_axis
from ..core.config import EVADER, PURSUER, GameConfig, PhysicsConfig, QLambdaConfig
from ..core.kinematic import FAR
from ..core.progress import progress_bar
from ..core.team_game import TeamGame
from ..core.team_kinematic import advance_team_game, stop_evader
from ..core.team_rules import END_FIRST, first_captures_game, period_team_game
from .qlambda import epsilon_greedy, learn_step, play_alpha, trace_capacity


@dataclass
class TeamQLambdaResult:
    q_tables: list[np.ndarray]          # one per table: [pursuer tables..., evader tables...]
    table_of: np.ndarray                # (R,) each robot's table
    actions: list[np.ndarray]           # [pursuer, evader] steering of each action index
    visits: list[np.ndarray]            # (S,) visits per state, one per table
    q_norm: np.ndarray                  # (episodes, tables) ||Q||_1 after each episode, eq. (25)
    q_min: np.ndarray                   # (episodes, tables)
    q_max: np.ndarray                   # (episodes, tables)
    episode_plays: np.ndarray           # (episodes,)
    episode_captured: np.ndarray        # (episodes,) the game ended by capture (game.end)
    episode_failed: np.ndarray          # (episodes,) the world failed (physics)
    config: QLambdaConfig
    pursuers: int

    @property
    def capture_rate(self) -> float:
        played = ~self.episode_failed
        return float(self.episode_captured[played].mean()) if played.any() else float("nan")

    def role_columns(self) -> list[int]:
        """[the pursuers' table, the evaders' table] (member 0's of each role with sharing = robot):
        the columns of q_norm, q_min and q_max that a 1v1 report reads as [pursuer, evader]."""
        return [int(self.table_of[0]), int(self.table_of[self.pursuers])]

    def role_q_table(self, role: int, member: int = 0) -> np.ndarray:
        """The Q table that steers `role`'s `member` (the role's with sharing = team)."""
        return self.q_tables[int(self.table_of[member if role == PURSUER else self.pursuers + member])]

    def arrays(self) -> dict:
        arrays = {f"q_{k}": q for k, q in enumerate(self.q_tables)}
        arrays.update({f"visits_{k}": v for k, v in enumerate(self.visits)})
        arrays.update(table_of=self.table_of, q_norm=self.q_norm, q_min=self.q_min, q_max=self.q_max,
                      episode_plays=self.episode_plays,
                      episode_captured=self.episode_captured, episode_failed=self.episode_failed)
        return arrays

    @classmethod
    def from_arrays(cls, arrays: dict, config: QLambdaConfig, game: GameConfig) -> TeamQLambdaResult:
        tables = int(np.asarray(arrays["table_of"]).max()) + 1
        actions = [action_values(limit, config.action_step) for limit in game.steer_limits]
        return cls([arrays[f"q_{k}"] for k in range(tables)], np.asarray(arrays["table_of"]), actions,
                   [arrays[f"visits_{k}"] for k in range(tables)], arrays["q_norm"], arrays["q_min"], arrays["q_max"],
                   arrays["episode_plays"],
                   arrays["episode_captured"], arrays["episode_failed"], config, game.pursuers)

    def lookup_table(self, role: int, member: int = 0) -> dict:
        """Algorithm 1 steps 7-8 for the table of `role`'s `member` (with sharing = team every
        member's is the role's): each state's greedy action, and whether it was visited."""
        robot = member if role == PURSUER else self.pursuers + member
        table = int(self.table_of[robot])
        index = greedy_actions(self.q_tables[table], self.actions[role])
        return {"states": state_centers(self.config), "action": self.actions[role][index],
                "visited": self.visits[table] > 0}


def table_layout(game: GameConfig, sharing: str) -> np.ndarray:
    """(R,) each robot's table index: [0] * n + [1] * m with sharing = team, 0..R-1 with robot."""
    if sharing == "team":
        return np.array([0] * game.pursuers + [1] * game.evaders, dtype=np.int64)
    return np.arange(game.robots, dtype=np.int64)


@njit(cache=True)
def _learn_robots(q_p, q_e, visits_p, visits_e, table_of, n, trace_state, trace_action, trace_value, trace_count,
                  states, actions, learning, terminal, reward, delta, delta_rate, draws, play, epsilon, rate, discount,
                  trace_decay, trace_floor, state_limit, state_step, per_axis):
    """Step 4e ii-v for every robot still learning (learning (R,)), in index order: observe s_{t+1},
    select a_{t+1} (eq. 9) on its table, update its traces and the table (eq. 13-15)."""
    for r in range(states.shape[0]):
        if not learning[r]:
            continue
        next_state = state_index(delta[0, r], delta_rate[0, r], state_limit, state_step, per_axis)
        if r < n:
            q, visits = q_p[table_of[r]], visits_p[table_of[r]]
        else:
            q, visits = q_e[table_of[r] - q_p.shape[0]], visits_e[table_of[r] - q_p.shape[0]]
        next_action = epsilon_greedy(q, next_state, epsilon, draws[play, r, 0], draws[play, r, 1])
        learn_step(q, trace_state[r], trace_action[r], trace_value[r], trace_count[r], visits, states[r], actions[r],
                   reward[0, r], next_state, terminal[r], rate, discount, trace_decay, trace_floor)
        states[r], actions[r] = next_state, next_action


@njit(cache=True)
def team_episode(poses, n, speeds, wheelbases, rules, q_p, q_e, visits_p, visits_e, table_of, trace_state,
                 trace_action, trace_value, trace_count, actions_p, actions_e, first, draws, alpha, alpha_per_play,
                 plays_before, epsilon, discount, trace_decay, trace_floor, state_limit, state_step, per_axis, alive,
                 pair_delta, pair_rate, pair_distance, target, previous_reward, capture_time, captured_by, delta,
                 delta_rate, distance, plays, start, turn_rates, moving, pair_fraction, fraction_now, capturer_now,
                 reward, steering):
    """Algorithm 1 steps 4c-4f for one kinematic team episode (game 0, started by the team
    game's reset): the plain loop of :func:`train` line for line. Returns (plays, ended by capture,
    failed)."""
    b = np.int64(0)
    robots = poses.shape[1]
    m = robots - n
    dt, radius = rules[0], rules[1]
    end_first = rules[END_FIRST] == 1.0
    states = np.empty(robots, dtype=np.int64)
    actions = first.copy()
    learning = np.empty(robots, dtype=np.bool_)
    terminal = np.empty(robots, dtype=np.bool_)
    caught = 0
    for j in range(m):
        if not alive[b, j]:
            caught += 1
    if (end_first and caught > 0) or caught == m:
        return 0, True, False
    for r in range(robots):                                                              # step 4c
        states[r] = state_index(delta[b, r], delta_rate[b, r], state_limit, state_step, per_axis)
    for play in range(draws.shape[0]):                                                   # step 4e
        for r in range(robots):
            learning[r] = r < n or alive[b, r - n]
            if not learning[r]:
                steering[b, r] = 0.0
            elif r < n:
                steering[b, r] = actions_p[actions[r]]
            else:
                steering[b, r] = actions_e[actions[r]]
        advance_team_game(b, poses, steering, alive, speeds, wheelbases, n, dt, radius, start, turn_rates, moving,
                          pair_fraction)
        for r in range(robots):
            if not (abs(poses[b, r, 0]) <= FAR and abs(poses[b, r, 1]) <= FAR and math.isfinite(poses[b, r, 2])):
                return play, False, True                  # a failed world is no transition to learn from
        if first_captures_game(b, pair_fraction, alive, end_first, fraction_now, capturer_now):
            for j in range(m):
                if capturer_now[b, j] >= 0:
                    stop_evader(b, n + j, fraction_now[b, j], dt, poses, start, turn_rates, moving)
        period_team_game(b, poses, plays, n, m, rules, speeds, fraction_now, capturer_now, alive, pair_delta, pair_rate,
                         pair_distance, target, previous_reward, capture_time, captured_by, reward, delta, delta_rate,
                         distance)
        caught = 0
        for j in range(m):
            if not alive[b, j]:
                caught += 1
        over = (end_first and caught > 0) or caught == m
        for r in range(robots):
            terminal[r] = over or (r >= n and learning[r] and capturer_now[b, r - n] >= 0)
        rate = play_alpha(plays_before + play + 1) if alpha_per_play else alpha
        _learn_robots(q_p, q_e, visits_p, visits_e, table_of, n, trace_state, trace_action, trace_value, trace_count,
                      states, actions, learning, terminal, reward, delta, delta_rate, draws, play, epsilon, rate,
                      discount, trace_decay, trace_floor, state_limit, state_step, per_axis)
        if over:                                                                         # step 4f
            return play + 1, True, False
    return draws.shape[0], False, False


def train(game_config: GameConfig, config: QLambdaConfig, rng: np.random.Generator, *, mode: str = "kinematic",
          physics: PhysicsConfig | None = None, fused: bool | None = None, quiet: bool = True) -> TeamQLambdaResult:
    """Algorithm 1 for every robot of a team game at once (see the module's docstring)."""
    game = TeamGame(game_config, 1, mode, physics)
    n, robots = game_config.pursuers, game_config.robots
    if fused is None:
        fused = mode == "kinematic"
    if fused and mode != "kinematic":
        raise ValueError(f"fused=True needs the kinematic simulator's compiled kernels; {mode} mode has none")
    # step 1: the states (delta, delta_rate) and each role's actions
    per_axis = states_per_axis(config)
    n_states = per_axis ** 2
    actions = [action_values(limit, config.action_step) for limit in game_config.steer_limits]
    table_of = table_layout(game_config, config.sharing)
    tables_p = int(table_of[:n].max()) + 1
    tables_e = int(table_of[n:].max()) + 1 - tables_p
    # steps 2-3: Q = 0 for every table, e = 0 for every robot (its traces as a short list)
    q_p = np.zeros((tables_p, n_states, len(actions[PURSUER])))
    q_e = np.zeros((tables_e, n_states, len(actions[EVADER])))
    visits_p, visits_e = np.zeros((tables_p, n_states), dtype=np.int64), np.zeros((tables_e, n_states), dtype=np.int64)
    capacity = trace_capacity(config, n_states)
    trace_state = np.zeros((robots, capacity), dtype=np.int64)
    trace_action = np.zeros((robots, capacity), dtype=np.int64)
    trace_value = np.zeros((robots, capacity))
    trace_count = np.zeros((robots, 1), dtype=np.int64)
    q_norm, q_min, q_max = (np.zeros((config.episodes, tables_p + tables_e)) for _ in range(3))
    plays = np.zeros(config.episodes, dtype=np.int64)
    captured = np.zeros(config.episodes, dtype=bool)
    failed = np.zeros(config.episodes, dtype=bool)
    per_play = config.alpha_schedule == "play"
    total_plays = 0
    simulator = game.simulator
    try:
        for episode in progress_bar(range(config.episodes), desc="phase 1: team Q(lambda)", quiet=quiet):
            i = episode + 1
            alpha = 1.0 / i                                                              # eq. (21)
            epsilon = config.epsilon_start - config.epsilon_start * i / config.episodes  # eq. (22)
            trace_count[:] = 0                                                           # e = 0 each episode
            starts = game.random_starts(rng, 1)                                          # steps 4a-4b
            first = np.array([int(rng.integers(len(actions[PURSUER if r < n else EVADER]))) for r in range(robots)],
                             dtype=np.int64)                                             # step 4d
            draws = rng.random((config.max_plays, robots, 2))    # step 4e iii's draws, (play, robot, [explore, action])
            game.reset(starts, config.max_plays)                                         # step 4c
            if fused:
                plays[episode], captured[episode], failed[episode] = team_episode(
                    simulator.poses, np.int64(n), simulator.speeds, simulator.wheelbases, game.rules, q_p, q_e, visits_p,
                    visits_e, table_of, trace_state, trace_action, trace_value, trace_count, actions[PURSUER],
                    actions[EVADER], first, draws, alpha, per_play, total_plays, epsilon, config.discount,
                    config.trace_decay, config.trace_floor, config.state_limit, config.state_step, per_axis, game.alive,
                    game.pair_delta, game.pair_rate, game.pair_distance, game.target, game.previous_reward,
                    game.capture_time, game.captured_by, game.delta, game.delta_rate, game.distance, game.game_plays,
                    simulator._start, simulator._turn_rates, simulator._moving, simulator._pair_fraction,
                    game._fraction_now, game._capturer_now, game._reward, game._steering)
            else:
                plays[episode], captured[episode], failed[episode] = _plain_episode(
                    game, config, q_p, q_e, visits_p, visits_e, table_of, trace_state, trace_action, trace_value,
                    trace_count, actions, first, draws, alpha, per_play, total_plays, epsilon, per_axis)
            total_plays += int(plays[episode])
            q_norm[episode] = [np.abs(q).sum() for q in (*q_p, *q_e)]                  # eq. (25)
            q_min[episode] = [q.min() for q in (*q_p, *q_e)]
            q_max[episode] = [q.max() for q in (*q_p, *q_e)]
    finally:
        game.close()
    return TeamQLambdaResult([*q_p, *q_e], table_of, actions, [*visits_p, *visits_e], q_norm, q_min, q_max, plays,
                             captured, failed, config, n)


def _plain_episode(game: TeamGame, config, q_p, q_e, visits_p, visits_e, table_of, trace_state, trace_action, trace_value,
                   trace_count, actions, first, draws, alpha, per_play, total_plays, epsilon, per_axis):
    """Steps 4c-4f over the team game, any simulator: :func:`team_episode` line for line."""
    n, robots = game.pursuers, game.robots
    if game.done[0]:
        return 0, not game.failed[0], False
    states = np.array([state_index(game.delta[0, r], game.delta_rate[0, r], config.state_limit, config.state_step,
                                   per_axis) for r in range(robots)], dtype=np.int64)
    chosen = first.copy()
    steering = np.zeros((1, robots))
    played = 0
    while not game.done[0]:
        learning = np.concatenate([np.ones(n, dtype=bool), game.alive[0]])
        for r in range(robots):
            steering[0, r] = actions[PURSUER if r < n else EVADER][chosen[r]] if learning[r] else 0.0
        captured_now, failed_now = game.advance_checked(steering)
        if failed_now[0]:
            return played, False, True
        over = game.done[0] and (~game.alive[0]).sum() >= (1 if game.config.end == "first" else game.evaders)
        terminal = np.array([over or (r >= n and bool(captured_now[0, r - n])) for r in range(robots)])
        rate = float(play_alpha(total_plays + played + 1)) if per_play else alpha
        _learn_robots(q_p, q_e, visits_p, visits_e, table_of, np.int64(n), trace_state, trace_action, trace_value,
                      trace_count, states, chosen, learning, terminal, game.last_reward, game.delta, game.delta_rate,
                      draws, played, epsilon, rate, config.discount, config.trace_decay, config.trace_floor,
                      config.state_limit, config.state_step, per_axis)
        played += 1
        if over:
            return played, True, False
    return played, False, False
