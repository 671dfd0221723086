"""Learning in team games: Q(lambda) for teams (Algorithm 1), against the 1v1 learner and by hand."""
import dataclasses

import numpy as np
import pytest

from pe_mujoco.core.config import EVADER, PURSUER, GameConfig, QLambdaConfig
from pe_mujoco.learn import qlambda, team_qlambda

SMALL = QLambdaConfig(episodes=12, max_plays=300)


@pytest.mark.parametrize("fused", [True, False])
def test_a_team_of_one_against_one_learns_the_1v1_tables_bit_for_bit(fused):
    game = GameConfig()
    one = qlambda.train(game, SMALL, np.random.default_rng(4), fused=fused)
    team = team_qlambda.train(game, SMALL, np.random.default_rng(4), fused=fused)
    np.testing.assert_array_equal(team.q_tables[0], one.q_tables[PURSUER])
    np.testing.assert_array_equal(team.q_tables[1], one.q_tables[EVADER])
    np.testing.assert_array_equal(team.visits[0], one.visits[PURSUER])
    np.testing.assert_array_equal(team.episode_plays, one.episode_plays)
    np.testing.assert_array_equal(team.episode_captured, one.episode_captured)


@pytest.mark.parametrize("size", [(2, 1), (2, 2)])
@pytest.mark.parametrize("sharing", ["team", "robot"])
def test_the_compiled_team_episode_is_the_plain_loop_bit_for_bit(size, sharing):
    game = GameConfig(pursuers=size[0], evaders=size[1])
    config = dataclasses.replace(SMALL, sharing=sharing)
    fused = team_qlambda.train(game, config, np.random.default_rng(8), fused=True)
    plain = team_qlambda.train(game, config, np.random.default_rng(8), fused=False)
    assert len(fused.q_tables) == (2 if sharing == "team" else sum(size))
    for a, b in zip(fused.q_tables, plain.q_tables):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(fused.episode_plays, plain.episode_plays)
    assert np.abs(fused.q_tables[0]).sum() > 0
    assert max(np.abs(q).max() for q in fused.q_tables) <= 1.0 / (1.0 - config.discount) + 1e-12   # |Q| <= 1/(1-gamma)


def test_one_period_of_a_two_member_teams_shared_table_update_worked_out_by_hand():
    """Two pursuers share one table. In the first period each member's trace is 1 on its own
    (state, action) and 0 elsewhere, so eq. (15) with Q = 0 gives Q(s_i, a_i) += alpha * r_i for
    each member i in turn (the target r + gamma max Q(s') is r while the table is 0 at s'); where
    both members share (s, a), the second sees the first's update: Q += alpha (r_1 - Q)."""
    game = GameConfig(pursuers=2)
    config = QLambdaConfig(episodes=1, max_plays=1, epsilon_start=0.0)
    rng = np.random.default_rng(0)
    result = team_qlambda.train(game, config, rng, fused=False)
    # replay the draws and the one period by hand
    from pe_mujoco.control.tabular import action_values, state_index, states_per_axis
    from pe_mujoco.core.team_game import TeamGame
    rng = np.random.default_rng(0)
    team = TeamGame(game, 1)
    starts = team.random_starts(rng, 1)
    actions_p = action_values(game.pursuer_steer_limit, config.action_step)
    actions_e = action_values(game.evader_steer_limit, config.action_step)
    first = [int(rng.integers(len(actions_p))), int(rng.integers(len(actions_p))), int(rng.integers(len(actions_e)))]
    team.reset(starts, 10)
    per_axis = states_per_axis(config)
    states = [state_index(team.delta[0, r], 0.0, config.state_limit, config.state_step, per_axis) for r in range(3)]
    step = team.step(np.array([[actions_p[first[0]], actions_p[first[1]], actions_e[first[2]]]]))
    reward = step.reward[0]
    after = [state_index(team.delta[0, r], team.delta_rate[0, r], config.state_limit, config.state_step, per_axis)
             for r in range(3)]
    alpha, gamma = 1.0, config.discount                      # eq. (21), episode 1
    expected = np.zeros_like(result.q_tables[0])
    for member in (0, 1):                                    # member 0 first, then member 1 on the updated table
        s, a = states[member], first[member]
        target = reward[member] + gamma * expected[after[member]].max()   # eq. (13); the horizon is not terminal
        expected[s, a] += alpha * 1.0 * (target - expected[s, a])         # eq. (15), its own trace e = 1 there
    assert reward[0] != reward[1]                            # two members, two transitions
    np.testing.assert_allclose(result.q_tables[0], expected, rtol=0, atol=1e-15)
    evader = np.zeros_like(result.q_tables[1])
    evader[states[2], first[2]] = alpha * reward[2]
    np.testing.assert_allclose(result.q_tables[1], evader, rtol=0, atol=1e-15)


def test_with_robot_sharing_each_robot_updates_only_its_own_table():
    """sharing = robot: a table's visits are its robot's plays alone (each pursuer learns in every
    play), and only states its robot visited carry values; sharing = team: the pursuers' one table
    counts both members' visits."""
    game = GameConfig(pursuers=2, evaders=1)
    robot = team_qlambda.train(game, dataclasses.replace(SMALL, sharing="robot"), np.random.default_rng(3))
    total = int(robot.episode_plays.sum())
    for k in (0, 1):
        assert robot.visits[k].sum() == total
        touched = np.flatnonzero(np.abs(robot.q_tables[k]).sum(axis=1))
        assert set(touched) <= set(np.flatnonzero(robot.visits[k]))
    assert not np.array_equal(robot.q_tables[0], robot.q_tables[1])
    team = team_qlambda.train(game, SMALL, np.random.default_rng(3))
    assert team.visits[0].sum() == 2 * int(team.episode_plays.sum())


def _straight(population: int) -> np.ndarray:
    """Fuzzy controllers that always steer 0 (every consequent K = 0; sigmas 1)."""
    params = np.zeros((population, 21))
    params[:, 6:12] = 1.0
    return params


def test_the_team_fitness_against_hand_timed_games():
    """Everyone drives straight along +x: a pursuer 1 m/s behind an evader at 0.5 m/s closes at
    0.5 m/s, so it catches the evader d m ahead at (d - l) / 0.5 s. Two evaders, end = all: the
    team's time is the later capture; end = first: the earlier; an evader nobody is behind escapes."""
    from pe_mujoco.learn.coevolution import capture_time_fitness, population_game, population_games
    radius = 0.1
    for end, expected in (("all", (6.0 - radius) / 0.5), ("first", (3.0 - radius) / 0.5)):
        game = GameConfig(pursuers=2, evaders=2, end=end, pursuer_start=[(0.0, 0.0, 0.0), (0.0, 20.0, 0.0)],
                          eval_evader_start=[(3.0, 0.0, 0.0), (6.0, 20.0, 0.0)])
        team = population_game(game, 3)
        rollout = population_games(team, _straight(3), _straight(3), np.array(game.start_poses()), 300)
        assert np.allclose(rollout.capture_time, expected, atol=1e-9)
        pursuer_fitness, evader_fitness = capture_time_fitness(30.0)(rollout)
        assert np.allclose(pursuer_fitness, expected, atol=1e-9) and np.allclose(evader_fitness, expected, atol=1e-9)
    game = GameConfig(pursuers=2, evaders=2, pursuer_start=[(0.0, 0.0, 0.0), (0.0, 20.0, 0.0)],
                      eval_evader_start=[(3.0, 0.0, 0.0), (6.0, 40.0, 0.0)])        # evader 1 ahead of nobody
    rollout = population_games(population_game(game, 2), _straight(2), _straight(2), np.array(game.start_poses()), 300)
    assert np.isnan(rollout.capture_time).all()
    assert (capture_time_fitness(30.0)(rollout)[0] == 30.0).all()           # an escape scores the horizon


@pytest.mark.parametrize("size", [(2, 1), (2, 2)])
def test_qlbgfc_and_the_reward_ga_train_team_controllers(size):
    from pe_mujoco.core.config import preset, with_overrides
    from pe_mujoco.study.pipeline import driver
    config = with_overrides(preset("quick"), {"game.pursuers": size[0], "game.evaders": size[1], "qlambda.episodes": 20,
                                              "stage1.iterations": 5, "stage2.iterations": 5, "reward_ga.iterations": 5})
    trained = driver.train("qlbgfc", config)
    assert trained.phase1.q_tables[0].shape == (121, 11) and len(trained.phase1.q_tables) == 2
    assert trained.stage2.starts.shape == (5, sum(size), 3)                      # one team start per iteration
    pursuer, evader = trained.controllers("qlbgfc")
    assert pursuer.shape == (21,) and evader.shape == (21,)
    again = driver.train("qlbgfc", config)
    np.testing.assert_array_equal(again.stage2.best[0], pursuer)                  # seeded: the same controllers
    ga = driver.train("reward_ga", config)
    assert np.isfinite(ga.reward_ga.best_fitness).all()


TINY = {"qlambda.episodes": 8, "qlambda.max_plays": 200, "stage1.iterations": 3, "stage1.population": 10,
        "stage1.validation_starts": 2, "stage1.candidates": 2, "stage2.iterations": 3, "stage2.population": 10,
        "stage2.validation_starts": 2, "stage2.candidates": 2, "stage2.plays": 200, "reward_ga.iterations": 3,
        "reward_ga.population": 10, "reward_ga.validation_starts": 2, "reward_ga.candidates": 2, "reward_ga.plays": 200,
        "eval_plays": 400}


@pytest.mark.parametrize("mode", ["kinematic", "physics"])
def test_reproduce_learns_and_reports_a_team_game(tmp_path, mode):
    import json

    from pe_mujoco.core.config import preset, with_overrides
    from pe_mujoco.study.studies import reproduce
    config = with_overrides(preset("quick", mode=mode), {"game.pursuers": 2, "game.evaders": 2, **TINY})
    results = reproduce.run(config, tmp_path / "run", log=lambda *a: None)
    team = results["team"]
    assert team["pursuers"] == 2 and team["evaders"] == 2 and len(team["starts"]) == 4
    for name in ("classical", "qlambda", "reward_ga", "qlbgfc"):
        played = team["games"][name]
        assert len(played["capture_time_s"]) == 2                     # each evader's capture time
        times = [t for t in played["capture_time_s"] if t is not None]
        expected = max(times) if len(times) == 2 else None           # end = all: the last capture, or none
        assert results["capture_time_s"][name] == expected
    paths = np.load(tmp_path / "run" / "trajectories.npz")
    assert paths["qlbgfc"].shape[1:] == (4, 3)
    report = (tmp_path / "run" / "report.md").read_text()
    assert "### Each evader" in report and "evader_1" in report
    assert (tmp_path / "run" / "figures" / "fig8_paths_techniques.png").is_file()
    assert json.loads((tmp_path / "run" / "config.json").read_text())["game"]["pursuers"] == 2


def test_the_team_size_study_trains_evaluates_and_resumes(tmp_path):
    import json

    from pe_mujoco.study.studies import teams
    tiny = {"qlambda.episodes": 6, "qlambda.max_plays": 150, "stage1.iterations": 2, "stage1.population": 8,
            "stage1.validation_starts": 2, "stage1.candidates": 2, "stage2.iterations": 2, "stage2.population": 8,
            "stage2.validation_starts": 2, "stage2.candidates": 2, "stage2.plays": 150, "reward_ga.iterations": 2,
            "reward_ga.population": 8, "reward_ga.validation_starts": 2, "reward_ga.candidates": 2, "reward_ga.plays": 150}
    arguments = dict(sizes=["1v1", "2v1"], seeds=2, modes=["kinematic"], starts=6, horizon_s=30.0, workers=1,
                     overrides=tiny, log=lambda *a: None)
    results = teams.run(tmp_path / "study", **arguments)
    data = results["results"]["kinematic"]
    assert set(data["qlbgfc@kinematic/team/vs_classical"]) == {"1v1", "2v1"}
    assert "2v1" in data["qlbgfc@kinematic/1v1/vs_learned"] and "1v1" not in data["qlbgfc@kinematic/1v1/vs_learned"]
    # the rate over seeds from the job files themselves: the share of games whose team time is a number
    rates = []
    for seed in range(2):
        job = json.loads((tmp_path / "study" / "jobs" / f"eval_2v1_kinematic_s{seed}" / "result.json").read_text())
        times = np.array(job["games"]["classical/vs_classical"]["team_time"], dtype=float)
        rates.append(np.isfinite(times).mean())
    entry = data["classical/vs_classical"]["2v1"]
    assert entry["rate"]["mean"] == pytest.approx(np.mean(rates))
    assert [e["rate"] for e in entry["per_seed"]] == pytest.approx(rates)
    assert (tmp_path / "study" / "figures" / "capture_time_vs_size.png").is_file()
    assert (tmp_path / "study" / "figures" / "paths_ideal_vs_physics.png").is_file()
    assert results["paths"]["size"] == "2v1" and np.load(tmp_path / "study" / "paths.npz")["kinematic"].shape[1:] == (3, 3)
    assert "## Evaluated in ideal (kinematic)" in (tmp_path / "study" / "report.md").read_text()
    again = teams.run(tmp_path / "study", resume=True, **arguments)              # every job done: nothing reruns
    assert again["results"] == results["results"]


def test_reproduce_over_seeds_evaluates_a_team_game_on_held_out_team_starts(tmp_path):
    import json

    from pe_mujoco.study.studies import seeds
    overrides = {**TINY, "game.pursuers": 2}
    summary = seeds.run(tmp_path / "seeds", seeds=2, scale="quick", mode="kinematic", overrides=overrides, workers=1,
                        video=None, log=lambda *a: None)
    assert len(summary["per_seed"]) == 2
    heldout = json.loads((tmp_path / "seeds" / "seed_0" / "heldout.json").read_text())
    starts = np.array(heldout["starts"])
    assert starts.shape == (seeds.HELDOUT_STARTS, 3, 3)                 # team starts, drawn for 2v1
    times = np.array(heldout["capture_time_s"]["classical_vs_classical"], dtype=float)
    entry = summary["per_seed"][0]["heldout"]["classical_vs_classical"]
    assert entry["capture_rate"] == pytest.approx(np.isfinite(times).mean())
    assert (tmp_path / "seeds" / "summary.md").is_file()


def test_the_team_reading_names_each_training_mode_and_compares_intervals():
    from pe_mujoco.study.reports.teams import reading

    def entry(rate, half):
        return {"rate": {"mean": rate, "half_width": half}, "time_s": {"mean": 10.0, "half_width": 1.0}, "failed": 0}
    matchups = {"classical/vs_classical": {"2v1": entry(1.0, 0.0)},
                "classical/vs_sharp-turn": {"2v1": entry(0.1, 0.0)},
                "qlbgfc@kinematic/team/vs_classical": {"2v1": entry(0.9, 0.05)},   # 0.85..0.95 above 0.2..0.4
                "qlbgfc@kinematic/1v1/vs_classical": {"2v1": entry(0.3, 0.1)},
                "qlbgfc@physics/team/vs_classical": {"2v1": entry(0.5, 0.2)},      # 0.3..0.7 overlaps 0.4..0.6
                "qlbgfc@physics/1v1/vs_classical": {"2v1": entry(0.5, 0.1)}}
    lines = reading({"results": {"physics": matchups}, "settings": {"sizes": ["2v1"]}})
    assert "- physics: the classical team against the sharp-turn evader: 2v1 10% in 10.0 s." in lines
    kinematic = next(line for line in lines if "trained in kinematic team games" in line)
    physics = next(line for line in lines if "trained in physics team games" in line)
    assert " beats its 1v1 controllers (trained in kinematic)" in kinematic and "(90% against 30%" in kinematic
    assert "is level with" in physics and "(trained in physics)" in physics
