"""Steering a team game: each robot runs a 1v1 policy of its role toward its assigned opponent.

    players = TeamPlayers(game, ClassicalPolicy(PURSUER, game), SharpTurnEvader(game))   # shared by each team
    players = TeamPlayers(game, [p0, p1, p2], evader)                                    # or one per robot
    outcome = play_team_games(TeamGame(game, B), players, starts, max_plays)

A 1v1 policy (classical, sharp-turn, a Q table, a fuzzy controller, a saved policy file) takes
the robot's :meth:`~pe_mujoco.core.team_game.TeamObservation.pair_view`: the 1v1 observation of
the robot and its assigned opponent, so the paper's two-input controllers stay meaningful for
every robot of a team.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.config import EVADER, PURSUER, GameConfig
from ..core.team_game import TeamGame, TeamObservation
from .fuzzy import flc_output
from .policies import ClassicalPolicy, FuzzyPolicy, LookupTablePolicy
from .tabular import state_indices


class TeamPlayers:
    """Every robot's steering (B, R) from one policy per role (the team shares it) or a list of
    one policy per member ([pursuer policies...], [evader policies...])."""

    def __init__(self, game: GameConfig, pursuer, evader):
        self.game = game
        self.limits = game.robot_values("steer_limit")
        self.policies = self._members("pursuer", pursuer, game.pursuers, PURSUER) + self._members(
            "evader", evader, game.evaders, EVADER)

    @staticmethod
    def _members(role: str, policy, members: int, index: int) -> list:
        policies = list(policy) if isinstance(policy, (list, tuple)) else [policy] * members
        if len(policies) != members:
            raise ValueError(f"{role} policies: give one policy or a list of {members} (one for each member), "
                             f"got {len(policies)}")
        for member in policies:
            if getattr(member, "role", index) != index:
                raise ValueError(f"a {role} policy must steer the {role} (role {index}), got one of role {member.role}")
        return policies

    def __call__(self, obs: TeamObservation) -> np.ndarray:
        steering = np.empty(obs.delta.shape)
        for robot, policy in enumerate(self.policies):
            kind = type(policy)
            if kind is ClassicalPolicy:                  # u = sat(delta) toward the assigned opponent, at its own limit
                limit = self.limits[robot]
                steering[:, robot] = np.clip(obs.delta[:, robot], -limit, limit)
            elif kind is FuzzyPolicy:                    # it reads its own (delta, delta_rate): no pair view to build
                inputs = np.stack([obs.delta[:, robot], obs.delta_rate[:, robot]], axis=-1)
                steering[:, robot] = flc_output(policy.params, inputs, policy.steer_limit)
            elif kind is LookupTablePolicy:
                steering[:, robot] = policy.greedy_steering[state_indices(obs.delta[:, robot], obs.delta_rate[:, robot],
                                                                          policy.qlambda)]
            else:
                steering[:, robot] = policy(obs.pair_view(robot))
        return steering

    @property
    def names(self) -> list[str]:
        return [getattr(policy, "name", type(policy).__name__) for policy in self.policies]


@dataclass
class TeamOutcome:
    capture_time: np.ndarray        # (B, m) s, NaN: escaped, or any evader of a failed game
    captured_by: np.ndarray         # (B, m) the pursuer that caught each evader, -1: none (or a failed game)
    team_time: np.ndarray           # (B,) the last capture (end = all) or the first (end = first); NaN: none
    captured_count: np.ndarray      # (B,) evaders captured
    failed: np.ndarray              # (B,) the game failed (a diverged world): neither capture nor escape
    plays: np.ndarray               # (B,) periods played
    trajectories: np.ndarray | None = None    # (plays + 1, B, R, 3) every robot's poses, when recorded
    reward_sum: np.ndarray | None = None      # (B, R) each robot's summed rewards

    def outcomes(self) -> list[str]:
        """Each game's outcome: "captured" (the team's time is a number), "escaped" or "failed"."""
        return ["failed" if f else ("captured" if np.isfinite(t) else "escaped")
                for f, t in zip(self.failed, self.team_time)]


def play_team_games(game: TeamGame, players, starts=None, max_plays: int = 6000, *, record: bool = False,
                    fused: bool | None = None) -> TeamOutcome:
    """Play B team games to the end from `starts` ((R, 3) or (B, R, 3); None: the
    configuration's evaluation start). With `record`, every robot's poses after each period
    (a finished game's stay as they ended). `fused` (default: wherever it applies) plays
    kinematic games of one classical or fuzzy controller per role as one compiled call
    (:func:`~pe_mujoco.control.team_fused.team_rollout`), bit for bit the plain loop."""
    obs = game.reset(starts, max_plays)
    kinds = _fused_kinds(game, players) if fused is not False and not record else None
    if kinds is not None:
        return _fused_team_games(game, players, kinds, max_plays)
    track = [obs.poses] if record else None
    reward_sum = np.zeros((game.batch_size, game.robots))
    live = game.live_observation()                       # read by the players before each step, never kept
    while not game.done.all():
        game.play_step(players(live))
        reward_sum += game.last_reward
        if record:
            track.append(game.simulator.poses.copy())
    return _outcome(game, np.array(track) if record else None, reward_sum)


def _outcome(game: TeamGame, trajectories, reward_sum) -> TeamOutcome:
    """The games' results; a failed game's are neither captures nor escapes: no capture time, no captor."""
    failed = game.failed.copy()
    capture_time = np.where(failed[:, None], np.nan, game.capture_time)
    captured_by = np.where(failed[:, None], -1, game.captured_by)
    return TeamOutcome(capture_time, captured_by, game.team_time, game.captured_count, failed, game.game_plays.copy(),
                       trajectories, reward_sum)


def _fused_kinds(game: TeamGame, players) -> tuple[int, int] | None:
    """(pursuers' kind, evaders' kind) of the compiled path, or None where it does not apply."""
    from .team_fused import CLASSICAL, FUZZY
    if game.mode != "kinematic" or not isinstance(players, TeamPlayers):
        return None
    kinds = []
    for members in (players.policies[:game.pursuers], players.policies[game.pursuers:]):
        first = members[0]
        if any(member is not first for member in members):
            return None                                   # one controller per robot: the plain loop
        if type(first) is ClassicalPolicy:
            kinds.append(CLASSICAL)
        elif type(first) is FuzzyPolicy:
            kinds.append(FUZZY)
        else:
            return None
    return kinds[0], kinds[1]


def _fused_team_games(game: TeamGame, players: TeamPlayers, kinds, max_plays: int) -> TeamOutcome:
    from .team_fused import FUZZY, team_rollout
    b, n = game.batch_size, game.pursuers
    params, role_limits = [], []
    for kind, policy in zip(kinds, (players.policies[0], players.policies[n])):
        values = policy.params if kind == FUZZY else np.zeros(21)
        params.append(np.ascontiguousarray(np.broadcast_to(values, (b, 21)), dtype=np.float64))
        role_limits.append(float(policy.steer_limit))
    simulator = game.simulator
    reward_sum = np.zeros((b, game.robots))
    scratch = np.zeros((b, game.robots))
    team_rollout(simulator.poses, np.int64(n), np.array(kinds, dtype=np.int64), params[0], params[1],
                 np.array(role_limits), np.asarray(players.limits, dtype=float), simulator.speeds, simulator.wheelbases,
                 game.rules, max_plays,
                 game.alive, game.pair_delta, game.pair_rate, game.pair_distance, game.target, game.previous_reward,
                 game.capture_time, game.captured_by, game.delta, game.delta_rate, game.distance, game.game_plays,
                 game.done, game.failed, reward_sum, simulator._start, simulator._turn_rates, simulator._moving,
                 simulator._pair_fraction, game._fraction_now, game._capturer_now, game._reward, scratch)
    game.failure_reason[game.failed] = "the kinematic world diverged (MuJoCo warning or non-finite state)"
    simulator.failed[:] = game.failed
    return _outcome(game, None, reward_sum)
