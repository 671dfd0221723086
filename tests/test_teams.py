"""Teams: n pursuers against m evaders in both modes, against expectations worked out here."""
import math
import warnings

import numpy as np
import pytest

from pe_mujoco.control.policies import ClassicalPolicy, SharpTurnEvader
from pe_mujoco.control.teams import TeamPlayers, play_team_games
from pe_mujoco.core.config import EVADER, PURSUER, ConfigError, GameConfig
from pe_mujoco.core.game import BatchedGame
from pe_mujoco.core.team_game import TeamGame


def classical_players(game):
    return TeamPlayers(game, ClassicalPolicy(PURSUER, game), ClassicalPolicy(EVADER, game))


class Straight:
    """Steering 0 (an evader running straight on)."""
    role = EVADER

    def __call__(self, obs):
        return np.zeros(obs.delta.shape[0])


# -- configuration -------------------------------------------------------------------------------
def test_team_sizes_and_starts_are_validated_with_the_parameter_named():
    for bad, name in [(dict(pursuers=0), "game.pursuers"), (dict(evaders=2.5), "game.evaders"),
                      (dict(end="last"), "game.end"), (dict(assignment="random"), "game.assignment"),
                      (dict(pursuers=2, pursuer_start=[(0, 0, 0)] * 3), "pursuer_start"),
                      (dict(eval_evader_start=[(1, 2, 3, 4)]), "eval_evader_start")]:
        with pytest.raises(ConfigError, match=name):
            GameConfig(**bad)


def test_the_default_formation_is_line_abreast_across_the_heading():
    game = GameConfig(pursuers=3, evaders=2, formation_spacing=2.0, pursuer_start=(1.0, 1.0, math.pi / 2))
    poses = np.array(game.start_poses())
    # heading +y: "left" is -x; member 0 leftmost, 2 m apart, all heading +y
    np.testing.assert_allclose(poses[:3], [[-1, 1, math.pi / 2], [1, 1, math.pi / 2], [3, 1, math.pi / 2]], atol=1e-12)
    np.testing.assert_allclose(poses[3:], [[6, 8, 0], [6, 6, 0]], atol=1e-12)      # evaders heading 0: left is +y


def test_random_team_starts_put_each_evader_in_the_training_ring_around_the_formation():
    game = GameConfig(pursuers=3, evaders=2)
    starts = TeamGame(game, 500).random_starts(np.random.default_rng(0))
    centre = starts[:, :3, :2].mean(axis=1)
    distance = np.linalg.norm(starts[:, 3:, :2] - centre[:, None], axis=2)
    assert distance.min() >= 2.0 and distance.max() <= 10.0
    np.testing.assert_array_equal(starts[:, :3], np.broadcast_to(np.array(game.start_poses()[:3]), (500, 3, 3)))


def test_the_1v1_batched_game_refuses_nothing_of_today_and_a_team_game_takes_steering_per_robot():
    team = TeamGame(GameConfig(pursuers=2), 3)
    team.reset(None, 10)
    with pytest.raises(ValueError, match=r"steering must have shape \(3, 3\)"):
        team.step(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="finite"):
        team.step(np.full((3, 3), np.nan))


# -- at n = m = 1 the team game is the 1v1 game --------------------------------------------------------
@pytest.mark.parametrize("mode", ["kinematic", "physics"])
def test_at_one_against_one_the_team_game_is_the_1v1_game_period_by_period(mode):
    game = GameConfig()
    batch = 8 if mode == "kinematic" else 4
    one, team = BatchedGame(game, batch, mode), TeamGame(game, batch, mode)
    evaders = one.random_evader_starts(np.random.default_rng(3))
    observation = one.reset(evaders, 400)
    starts = np.stack([np.broadcast_to(game.pursuer_start, (batch, 3)), np.c_[evaders, np.zeros(batch)]], axis=1)
    team_observation = team.reset(starts, 400)
    while not one.done.all():
        result = one.step(np.clip(observation.delta[:, 0], -0.5, 0.5), np.clip(observation.delta[:, 1], -1, 1))
        team_result = team.step(np.clip(team_observation.delta, -team.steer_limits, team.steer_limits))
        observation, team_observation = result.observation, team_result.observation
        playing = ~one.done
        np.testing.assert_array_equal(observation.poses[playing], team_observation.poses[playing])
        np.testing.assert_array_equal(observation.delta_rate[playing], team_observation.delta_rate[playing])
        np.testing.assert_array_equal(result.reward, team_result.reward)
        np.testing.assert_array_equal(one.done, team.done)
    np.testing.assert_array_equal(one.capture_time, team.capture_time[:, 0])
    np.testing.assert_array_equal(one.capture_time, team.team_time)


# -- decoupling ---------------------------------------------------------------------------------------
def test_pairs_too_far_apart_to_interact_are_independent_1v1_games_bit_for_bit_in_kinematic_mode():
    rng = np.random.default_rng(7)
    pairs = 3
    offsets = np.array([[0.0, 0.0], [500.0, 0.0], [0.0, 500.0]])
    game = GameConfig(pursuers=pairs, evaders=pairs)
    one = BatchedGame(GameConfig(), pairs)           # the same pairs, each in a 1v1 game of its own
    evaders = one.random_evader_starts(rng) + offsets
    starts = np.zeros((game.robots, 3))
    starts[:pairs, :2] = offsets
    starts[pairs:, :2] = evaders
    one_observation = one.reset(evaders, 800, pursuer_starts=starts[:pairs])
    players = classical_players(game)
    team = TeamGame(game, 1)
    observation = team.reset(starts, 800)
    while not team.done[0]:
        observation = team.step(players(observation)).observation
        if not one.done.all():
            one_observation = one.step(np.clip(one_observation.delta[:, 0], -0.5, 0.5),
                                       np.clip(one_observation.delta[:, 1], -1, 1)).observation
        for k in range(pairs):
            if not one.done[k]:
                np.testing.assert_array_equal(observation.poses[0, [k, pairs + k]], one_observation.poses[k])
    np.testing.assert_array_equal(team.capture_time[0], one.capture_time)
    np.testing.assert_array_equal(team.captured_by[0], np.arange(pairs))
    assert team.team_time[0] == one.capture_time.max()


def test_pairs_too_far_apart_to_interact_are_independent_1v1_games_in_physics_within_a_micrometre():
    game = GameConfig(pursuers=2, evaders=2)
    starts = np.array([[0, 0, 0], [300, 0, 0], [6, 7, 0], [306, 3, 0]], dtype=float)
    team = play_team_games(TeamGame(game, 1, "physics"), classical_players(game), starts, 400, record=True)
    for k, evader in enumerate(([6.0, 7.0], [6.0, 3.0])):
        single = BatchedGame(GameConfig(), 1, "physics")
        observation = single.reset(np.array([evader]), 400)
        track = [observation.poses[0]]
        while not single.done[0]:
            observation = single.step(np.clip(observation.delta[:, 0], -0.5, 0.5),
                                      np.clip(observation.delta[:, 1], -1, 1)).observation
            track.append(observation.poses[0])
        track = np.array(track)
        pair = team.trajectories[: len(track) - 1, 0][:, [k, 2 + k], :2] - [300.0 * k, 0.0]
        assert np.abs(pair - track[:-1, :, :2]).max() < 1e-6
        assert abs(team.capture_time[0, k] - single.capture_time[0]) < 1e-6


# -- symmetry, capture, the end ------------------------------------------------------------------------
def test_two_pursuers_symmetric_about_the_evaders_line_of_flight_take_mirrored_paths():
    game = GameConfig(pursuers=2, pursuer_start=[(0.0, 4.0, 0.0), (0.0, -4.0, 0.0)], eval_evader_start=(8.0, 0.0))
    players = TeamPlayers(game, ClassicalPolicy(PURSUER, game), Straight())
    out = play_team_games(TeamGame(game, 1), players, None, 2000, record=True)
    paths = out.trajectories[:, 0]
    np.testing.assert_allclose(paths[:, 0, 0], paths[:, 1, 0], atol=1e-12)
    np.testing.assert_allclose(paths[:, 0, 1], -paths[:, 1, 1], atol=1e-12)
    np.testing.assert_allclose(paths[:, 0, 2], -paths[:, 1, 2], atol=1e-12)
    assert np.isfinite(out.team_time[0]) and out.captured_by[0, 0] == 0       # a tie goes to the lower index


def test_a_captured_evader_stays_where_it_was_caught_and_the_game_goes_on_for_the_others():
    game = GameConfig(pursuers=1, evaders=2, eval_evader_start=[(3.0, 0.0), (6.0, 8.0)])
    out = play_team_games(TeamGame(game, 1), classical_players(game), None, 3000, record=True)
    first = int(np.nanargmin(out.capture_time[0]))
    caught_at = int(out.capture_time[0, first] / game.control_period) + 1      # the period of the capture
    still = out.trajectories[caught_at:, 0, 1 + first]
    assert np.isfinite(out.capture_time[0]).all()                              # the pursuer then catches the other
    np.testing.assert_array_equal(still, np.broadcast_to(still[0], still.shape))
    pursuer = out.trajectories[caught_at, 0, 0, :2]
    assert np.linalg.norm(still[0, :2] - pursuer) <= game.capture_radius + game.pursuer_speed * game.control_period


def test_end_first_stops_at_the_first_capture_of_the_same_game_that_end_all_plays_on():
    starts = np.array([[0, 0, 0], [0, 6, 0], [4, 1, 0], [9, 9, 0]], dtype=float)
    results = {}
    for end in ("all", "first"):
        game = GameConfig(pursuers=2, evaders=2, end=end)
        results[end] = play_team_games(TeamGame(game, 1), classical_players(game), starts, 3000)
    every, first = results["all"], results["first"]
    assert np.isfinite(every.capture_time).all()
    assert first.captured_count[0] == 1
    assert first.team_time[0] == np.nanmin(every.capture_time[0])               # the same game up to then
    assert every.team_time[0] == every.capture_time[0].max() > first.team_time[0]


def test_an_evader_starting_within_the_capture_radius_is_captured_at_time_zero():
    game = GameConfig(pursuers=2, evaders=2, eval_evader_start=[(0.05, 1.0), (8.0, 8.0)])   # pursuer 0 at (0, 1)
    team = TeamGame(game, 1)
    team.reset(None, 10)
    assert team.capture_time[0, 0] == 0.0 and team.captured_by[0, 0] == 0 and team.alive[0].tolist() == [False, True]


# -- assignment -----------------------------------------------------------------------------------------
def _assigned(assignment, starts, pursuers, evaders):
    game = GameConfig(pursuers=pursuers, evaders=evaders, assignment=assignment)
    team = TeamGame(game, 1)
    team.reset(np.array(starts, dtype=float), 10)
    return team.target[0].tolist()


def test_assignment_rules_by_hand():
    # pursuers at x = 0, 1, 2; evaders at x = 10 and x = -10 (all on y = 0)
    # pursuers at x = 0, 1, 2; evaders at x = 10 and x = -9 (all on y = 0)
    starts = [[0, 0, 0], [1, 0, 0], [2, 0, 0], [10, 0, 0], [-9, 0, 0]]
    assert _assigned("nearest", starts, 3, 2) == [1, 0, 0, 2, 0]     # pursuer 0 is nearer x = -9
    assert _assigned("fixed", starts, 3, 2) == [0, 1, 0, 2, 0]       # i mod m; an evader always its nearest
    # balanced: 1 or 2 pursuers each; the least summed distance (9 + 9 + 8) sends pursuer 0 to -9
    assert _assigned("balanced", starts, 3, 2)[:3] == [1, 0, 0]
    starts = [[0, 0, 0], [1, 0, 0], [2, 0, 0], [10, 0, 0], [-10, 0, 0]]
    assert _assigned("nearest", starts, 3, 2)[:3] == [0, 0, 0]        # a tie (10 and 10) goes to evader 0
    assert _assigned("balanced", starts, 3, 2)[:3] == [1, 0, 0]
    # all three nearest the same evader: nearest piles them on it, balanced splits them
    starts = [[0, 0, 0], [1, 0, 0], [2, 0, 0], [10, 0, 0], [-30, 0, 0]]
    assert _assigned("nearest", starts, 3, 2)[:3] == [0, 0, 0]
    assert _assigned("balanced", starts, 3, 2)[:3] == [1, 0, 0]


def test_delta_rate_does_not_jump_when_the_assignment_switches():
    # the pursuer starts between two evaders, nearer evader 0, which runs off: it switches to evader 1
    game = GameConfig(pursuers=1, evaders=2, eval_evader_start=[(2.0, 0.5, 0.0), (-3.0, 0.0, 0.0)],
                      evader_speed=0.9)
    team = TeamGame(game, 1)
    observation = team.reset(None, 200)
    switched = False
    players = TeamPlayers(game, ClassicalPolicy(PURSUER, game), Straight())
    for _ in range(200):
        before = observation
        observation = team.step(players(observation)).observation
        if observation.target[0, 0] != before.target[0, 0]:
            switched = True
            # the rate is the new pair's own change over the period, bounded by the turn rates
            bound = (game.pursuer_speed * math.tan(0.5) / game.pursuer_wheelbase + 2 * (1 + 0.9) / 1.0) * 2
            assert abs(observation.delta_rate[0, 0]) < bound
        if team.done[0]:
            break
    assert switched


# -- a reference integrator written here from eq. (1) -----------------------------------------------------
def reference_capture_time(pursuers, evader, game, substeps=200, horizon=60.0, sharp_turn=False):
    """Classical pursuers (u = sat(delta) toward the evader) against the classical evader (u = sat(delta_e)
    away from its nearest pursuer), each steering held for T, eq. (1) integrated by midpoint steps.
    sharp_turn: the evader turns at full lock, to the side of the nearest pursuer's heading it is on,
    once that pursuer is nearer than its minimum turning radius R_p / tan(u_p)."""
    poses = [list(p) for p in pursuers] + [list(evader)]
    n = len(pursuers)
    dt = game.control_period / substeps
    t = 0.0
    while t < horizon:
        xe, ye, te = poses[n]
        distances = [math.hypot(xe - p[0], ye - p[1]) for p in poses[:n]]
        near = int(np.argmin(distances))
        steering = []
        for i in range(n):
            bearing = math.atan2(ye - poses[i][1], xe - poses[i][0])
            delta = math.remainder(bearing - poses[i][2], 2 * math.pi)
            steering.append(max(-0.5, min(0.5, delta)))
        bearing = math.atan2(ye - poses[near][1], xe - poses[near][0])
        if sharp_turn and distances[near] < 1.0 / math.tan(0.5):
            steering.append(1.0 if math.remainder(bearing - poses[near][2], 2 * math.pi) >= 0 else -1.0)
        else:
            steering.append(max(-1.0, min(1.0, math.remainder(bearing - te, 2 * math.pi))))
        speeds = [game.pursuer_speed] * n + [game.evader_speed]
        for _ in range(substeps):
            for pose, u, v in zip(poses, steering, speeds):
                omega = v * math.tan(u) / 1.0
                mid = pose[2] + 0.5 * omega * dt
                pose[0] += v * math.cos(mid) * dt
                pose[1] += v * math.sin(mid) * dt
                pose[2] += omega * dt
            t += dt
            if min(math.hypot(poses[n][0] - p[0], poses[n][1] - p[1]) for p in poses[:n]) <= game.capture_radius:
                return t
    return math.nan


@pytest.mark.parametrize("pursuers", [2, 3])
def test_classical_teams_against_the_classical_evader_match_a_reference_integrator(pursuers):
    starts = [(0.0, 0.0, 0.0), (0.0, 3.0, 0.0), (-2.0, -2.0, 0.5)][:pursuers]
    evader = (6.0, 7.0, 0.0)
    game = GameConfig(pursuers=pursuers, pursuer_start=starts, eval_evader_start=evader[:2])
    out = play_team_games(TeamGame(game, 1), classical_players(game), None, 6000)
    expected = reference_capture_time(starts, evader, game)
    assert abs(out.team_time[0] - expected) < 2e-3
    one = play_team_games(TeamGame(GameConfig(), 1), classical_players(GameConfig()), None, 6000)
    assert out.team_time[0] < one.team_time[0]                  # more pursuers catch it sooner


def test_the_sharp_turn_evader_escapes_two_pursuers_in_close_formation_and_is_caught_by_a_wider_one():
    def play(game, mode="kinematic"):
        players = TeamPlayers(game, ClassicalPolicy(PURSUER, game), SharpTurnEvader(game))
        return play_team_games(TeamGame(game, 1, mode), players, None, 3000, record=True)
    assert play(GameConfig()).outcomes() == ["escaped"]                     # one pursuer, from (6, 7), as in 1v1
    close = play(GameConfig(pursuers=2))                                    # 2 m apart
    assert close.outcomes() == ["escaped"]
    # ideal points pass through each other: the two classical pursuers end up on one path
    end = close.trajectories[-1, 0]
    assert np.linalg.norm(end[0, :2] - end[1, :2]) < 1e-3
    wide = GameConfig(pursuers=2, formation_spacing=6.0)                   # 6 m apart: the second one catches it
    caught = play(wide)
    starts = wide.start_poses()
    expected = reference_capture_time(starts[:2], starts[2], wide, sharp_turn=True)
    assert caught.outcomes() == ["captured"] and abs(caught.team_time[0] - expected) < 2e-3
    assert caught.captured_by[0, 0] == 1


# -- collisions ------------------------------------------------------------------------------------------
def _head_on(mode, collide):
    game = GameConfig(pursuers=2, pursuer_start=[(-4.0, 0.0, 0.0), (4.0, 0.05, math.pi)], eval_evader_start=(0.0, 80.0))
    team = TeamGame(game, 1, mode, {"collide_cars": collide})
    team.reset(None, 100)
    track, contacts = [], 0
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _ in range(80):
            team.step(np.zeros((1, 3)))
            track.append(team.simulator.poses[0, :2].copy())
            if mode == "physics":
                data = team.simulator.data
                chassis = {team.simulator.model.body(f"{name}/chassis").id for name in ("pursuer_0", "pursuer_1")}
                contacts += sum(1 for c in data.contact[: data.ncon]
                                if {team.simulator.model.geom_bodyid[c.geom[0]],
                                    team.simulator.model.geom_bodyid[c.geom[1]]} == chassis)
    return np.array(track), contacts


def test_two_pursuers_driven_head_on_pass_through_each_other_in_kinematic_mode_and_collide_in_physics():
    ideal, _ = _head_on("kinematic", False)
    assert ideal[-1, 0, 0] > 3.0 and ideal[-1, 1, 0] < -3.0               # straight through
    ghosts, contacts = _head_on("physics", False)
    assert contacts == 0 and ghosts[-1, 0, 0] > 3.0                         # collide_cars off: they pass too
    crashed, contacts = _head_on("physics", True)
    assert contacts > 0
    assert (crashed[:, 0, 0] < crashed[:, 1, 0]).all()                      # never through each other
    assert np.abs(crashed[-1] - ideal[-1]).max() > 1.0                      # deflected


def test_with_collisions_a_pursuer_touching_an_evader_captures_it():
    game = GameConfig(pursuers=2, evaders=1, pursuer_start=[(0.0, 0.0, 0.0), (0.0, 3.0, 0.0)],
                      eval_evader_start=(4.0, 0.0))
    out = play_team_games(TeamGame(game, 1, "physics", {"collide_cars": True}),
                          TeamPlayers(game, ClassicalPolicy(PURSUER, game), Straight()), None, 400)
    plain = play_team_games(TeamGame(game, 1, "physics"), TeamPlayers(game, ClassicalPolicy(PURSUER, game), Straight()),
                            None, 400)
    assert out.team_time[0] < plain.team_time[0]                  # the chassis touch before the points meet


def test_balanced_refuses_team_sizes_it_cannot_enumerate():
    with pytest.raises(ConfigError, match="balanced"):
        TeamGame(GameConfig(pursuers=8, evaders=8, assignment="balanced"), 1)


# -- rewards and per-robot parameters, by hand ---------------------------------------------------------------
def test_each_robots_reward_is_eq_8_on_its_own_pair_evaluated_by_hand():
    game = GameConfig(pursuers=2, pursuer_start=[(0.0, 0.0, 0.0), (0.0, 10.0, 0.0)], eval_evader_start=(5.0, 0.0),
                      pursuer_speeds=(1.0, 2.0))
    team = TeamGame(game, 1)
    team.reset(None, 10)
    reward = team.step(np.zeros((1, 3))).reward[0]            # everyone straight on along +x for T = 0.1 s
    near = ((5.0 - 0.0) - (5.05 - 0.1)) / ((1.0 + 0.5) * 0.1)   # eq. (8), Delta D_max = (V_i + V_j) T
    far = (math.hypot(5.0, 10.0) - math.hypot(5.05 - 0.2, 10.0)) / ((2.0 + 0.5) * 0.1)
    assert reward[0] == pytest.approx(near, abs=1e-12) and reward[1] == pytest.approx(far, abs=1e-12)
    assert reward[2] == pytest.approx(-near, abs=1e-12)       # the evader: minus eq. (8) toward its nearest pursuer


def test_a_captured_evader_is_rewarded_zero_from_then_on():
    game = GameConfig(pursuers=1, evaders=2, eval_evader_start=[(0.5, 0.0), (8.0, 8.0)])
    team = TeamGame(game, 1)
    team.reset(None, 100)
    rewards = []
    while not team.done[0]:
        rewards.append(team.step(np.zeros((1, 3))).reward[0].copy())
        if len(rewards) > 40:
            break
    caught = int(np.nanargmin(team.capture_time[0]))
    period = int(team.capture_time[0, caught] / game.control_period)
    assert all(r[1 + caught] == 0.0 for r in rewards[period + 1:]) and rewards[period][1 + caught] != 0.0


def test_each_member_has_its_own_speed_and_wheelbase_in_both_modes():
    game = GameConfig(pursuers=2, pursuer_start=[(0.0, 0.0, 0.0), (0.0, 20.0, 0.0)], eval_evader_start=(0.0, 60.0),
                      pursuer_speeds=(1.0, 1.5), pursuer_wheelbases=(2.0, 1.0))
    steering = np.array([[0.3, 0.0, 0.0]])
    for mode in ("kinematic", "physics"):
        team = TeamGame(game, 1, mode)
        team.reset(None, 1000)
        track = [team.simulator.poses[0].copy()]
        for _ in range(300):
            team.step(steering)
            track.append(team.simulator.poses[0].copy())
        track = np.array(track)
        from pe_mujoco.core.geometry import fitted_circle
        radius = fitted_circle(track[100:, 0, :2])[2]
        assert radius == pytest.approx(2.0 / math.tan(0.3), rel=0.02)         # R / tan(u), the 2 m car's circle
        speed = np.linalg.norm(np.diff(track[100:, 1, :2], axis=0), axis=1).mean() / game.control_period
        assert speed == pytest.approx(1.5, rel=0.01)                              # its own speed
    from pe_mujoco.core.scene import CarIndex, compile_team_model
    model = compile_team_model(None, game)
    assert CarIndex(model, "pursuer_0").wheelbase == 2.0 and CarIndex(model, "pursuer_1").wheelbase == 1.0


def test_a_saved_1v1_controller_loads_for_any_team_size_and_steers_every_member(tmp_path):
    from pe_mujoco.control.fuzzy import parameter_bounds
    from pe_mujoco.control.policies import FuzzyPolicy
    from pe_mujoco.control.policy_files import load_policy, save_controller
    one = GameConfig()
    params = np.random.default_rng(0).uniform(*parameter_bounds(0.5), 21)
    path = save_controller(tmp_path / "p.json", PURSUER, params, one, "qlbgfc")
    game = GameConfig(pursuers=3, evaders=2)
    with warnings.catch_warnings():
        warnings.simplefilter("error")                    # no "other game parameters" warning for a team
        policy = load_policy(str(path), PURSUER, game)
    team = TeamGame(game, 4)
    observation = team.reset(team.random_starts(np.random.default_rng(1)), 10)
    steering = TeamPlayers(game, policy, ClassicalPolicy(EVADER, game))(observation)
    for robot in range(3):                                # each member: the controller on its own pair
        expected = FuzzyPolicy(PURSUER, params, game)(observation.pair_view(robot))
        np.testing.assert_array_equal(steering[:, robot], expected)
        np.testing.assert_array_equal(observation.pair_view(robot).delta[:, PURSUER], observation.delta[:, robot])


@pytest.mark.parametrize("size", [(1, 1), (3, 1), (2, 2)])
@pytest.mark.parametrize("end", ["all", "first"])
def test_the_compiled_team_path_is_the_plain_loop_bit_for_bit(size, end):
    from pe_mujoco.control.fuzzy import parameter_bounds
    from pe_mujoco.control.policies import FuzzyPolicy
    game = GameConfig(pursuers=size[0], evaders=size[1], end=end)
    rng = np.random.default_rng(5)
    batch = 64
    pursuers = (ClassicalPolicy(PURSUER, game), FuzzyPolicy(PURSUER, rng.uniform(*parameter_bounds(0.5), (batch, 21)), game))
    evaders = (ClassicalPolicy(EVADER, game), FuzzyPolicy(EVADER, rng.uniform(*parameter_bounds(1.0), (batch, 21)), game))
    captures = 0
    for pursuer, evader in [(p, e) for p in pursuers for e in evaders]:
        players = TeamPlayers(game, pursuer, evader)
        starts = TeamGame(game, batch).random_starts(np.random.default_rng(9))
        plain_game, fused_game = TeamGame(game, batch), TeamGame(game, batch)
        plain = play_team_games(plain_game, players, starts, 300, fused=False)
        fused = play_team_games(fused_game, players, starts, 300)
        np.testing.assert_array_equal(plain.capture_time, fused.capture_time)
        np.testing.assert_array_equal(plain.captured_by, fused.captured_by)
        np.testing.assert_array_equal(plain.plays, fused.plays)
        np.testing.assert_array_equal(plain.reward_sum, fused.reward_sum)
        np.testing.assert_array_equal(plain_game.simulator.poses, fused_game.simulator.poses)
        captures += np.isfinite(plain.capture_time).sum()
    assert captures > 0


def test_the_compiled_and_plain_paths_agree_where_members_have_their_own_steering_limits():
    from pe_mujoco.control.fuzzy import parameter_bounds
    from pe_mujoco.control.policies import FuzzyPolicy
    game = GameConfig(pursuers=2, pursuer_steer_limits=(0.5, 0.9))
    params = np.random.default_rng(2).uniform(*parameter_bounds(0.5), (64, 21))
    params[:, 12:] *= 3.0                                   # consequents beyond the role's limit: clipped to it
    players = TeamPlayers(game, FuzzyPolicy(PURSUER, params, game), ClassicalPolicy(EVADER, game))
    starts = TeamGame(game, 64).random_starts(np.random.default_rng(1))
    plain = play_team_games(TeamGame(game, 64), players, starts, 200, fused=False)
    fused = play_team_games(TeamGame(game, 64), players, starts, 200)
    np.testing.assert_array_equal(plain.capture_time, fused.capture_time)
    np.testing.assert_array_equal(plain.reward_sum, fused.reward_sum)


def test_a_failed_team_game_reports_no_capture_even_of_evaders_caught_before():
    game = GameConfig(pursuers=1, evaders=2, eval_evader_start=[(0.5, 0.0, 0.0), (3.0, 0.0, 0.0)], evader_speed=0.5)

    class RunAway:                 # the far evader's steering is fine; its position is made to diverge below
        role = EVADER

        def __call__(self, obs):
            return np.zeros(obs.delta.shape[0])
    team = TeamGame(game, 1)
    players = TeamPlayers(game, ClassicalPolicy(PURSUER, game), RunAway())
    team.reset(None, 200)
    for _ in range(30):
        team.play_step(players(team.live_observation()))
    assert np.isfinite(team.capture_time[0, 0])            # evader_0 was caught
    team.simulator.poses[0, 2, 0] = 1e13                     # evader_1 beyond kinematic.FAR: the world fails
    team.play_step(players(team.live_observation()))
    assert team.failed[0] and np.isnan(team.team_time[0]) and team.captured_count[0] == 0
    from pe_mujoco.control.teams import _outcome
    outcome = _outcome(team, None, np.zeros((1, 3)))
    assert np.isnan(outcome.capture_time).all() and (outcome.captured_by == -1).all()
    assert outcome.outcomes() == ["failed"]


def test_random_team_starts_keep_every_evader_clear_of_the_other_cars():
    game = GameConfig(pursuers=8, evaders=2)
    starts = TeamGame(game, 400).random_starts(np.random.default_rng(0))
    n, low = 8, game.train_start_distance[0]
    to_pursuers = np.linalg.norm(starts[:, n:, None, :2] - starts[:, None, :n, :2], axis=-1)
    between = np.linalg.norm(starts[:, n, :2] - starts[:, n + 1, :2], axis=-1)
    assert to_pursuers.min() >= low and between.min() >= low
    centre = starts[:, :n, :2].mean(axis=1)
    distance = np.linalg.norm(starts[:, n:, :2] - centre[:, None], axis=-1)
    assert distance.min() >= low and distance.max() <= game.train_start_distance[1]
