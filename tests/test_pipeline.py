"""The GA stages, the fused rollouts, and the whole reproduce pipeline at a tiny scale."""
import json

import numpy as np
import pytest

from pe_mujoco import BatchedGame, GameConfig, preset
from pe_mujoco.control.fuzzy import parameter_bounds
from pe_mujoco.control.policies import FuzzyPolicy
from pe_mujoco.control.rollout import play_games
from pe_mujoco.core.config import GAConfig, QLambdaConfig, with_overrides
from pe_mujoco.learn import qlambda, qlbgfc, reward_ga
from pe_mujoco.study.studies.reproduce import run


def random_population(rng, size, config):
    return [rng.uniform(*parameter_bounds(limit), (size, 21)) for limit in config.steer_limits]


def test_fused_fuzzy_rollout_matches_the_plain_batched_game_bit_for_bit(rng):
    config = GameConfig()
    populations = random_population(rng, 40, config)
    game = BatchedGame(config, 40)
    starts = game.random_evader_starts(rng) * 0.4
    policies = FuzzyPolicy(0, populations[0], config), FuzzyPolicy(1, populations[1], config)
    fused = play_games(game, *policies, starts, 400, fused=True)
    plain = play_games(game, *policies, starts, 400, fused=False)
    assert fused.captured.any() and not fused.captured.all()
    np.testing.assert_array_equal(fused.capture_time, plain.capture_time)
    np.testing.assert_array_equal(fused.reward_sum, plain.reward_sum)
    np.testing.assert_array_equal(fused.plays, plain.plays)


def test_stage1_fits_a_lookup_table_that_an_flc_can_represent(rng):
    config = GameConfig()
    states = qlambda.state_centers(QLambdaConfig())
    target_params = random_population(rng, 1, config)[0][0]
    from pe_mujoco.control.fuzzy import flc_on_points
    actions = flc_on_points(target_params[None], states, 0.5)[0]
    table = {"states": states, "action": actions, "visited": np.ones(121, dtype=bool)}
    ga = GAConfig(iterations=150, population=80)
    result = qlbgfc.stage1([table, {**table, "action": np.clip(actions * 2, -1, 1)}], config, ga, rng)
    assert result.best_mse[-1, 0] < 0.2 * result.best_mse[0, 0]
    assert result.best_mse[-1, 0] < 2e-3
    assert np.all(np.diff(result.best_mse[:, 0]) <= 1e-15)      # elitist: the best never gets worse


def pursuit_flc(consequents):
    """MFs at -1, 0, 1 (sigma 0.4) on both inputs; K by MF of delta (rows)."""
    return np.array([-1.0, 0.0, 1.0, -1.0, 0.0, 1.0] + [0.4] * 6 + list(np.repeat(consequents, 3)))


def test_stage2_keeps_the_pursuers_that_capture_fastest_and_evaders_that_last_longest(rng):
    config = GameConfig()
    good, circling = pursuit_flc([-0.5, 0.0, 0.5]), pursuit_flc([0.5, 0.5, 0.5])
    # circling pursuers first, so that a tie (both escape) would keep them: the test only passes on real captures
    pursuers = np.array([circling] * 10 + [good] * 10)
    evaders = np.array([pursuit_flc([0.0, 0.0, 0.0])] * 20)       # run straight
    evaders[:, 12] += np.linspace(0, 1e-9, 20)                    # tag each evader with its game
    stage1 = qlbgfc.Stage1Result([pursuers, evaders], np.zeros((1, 2)))
    ga = GAConfig(iterations=1, population=20, plays=600, parent_fraction=0.5)
    result = qlbgfc.stage2(stage1, config, ga, rng)
    parents_p, parents_e = result.populations[0][:10], result.populations[1][:10]
    np.testing.assert_array_equal(parents_p, np.array([good] * 10))
    # the evaders kept are those that played the circling pursuers (longest capture time), i.e. games 0-9
    assert set(np.round(parents_e[:, 12] - evaders[0, 12], 15)) == set(np.round(evaders[:10, 12] - evaders[0, 12], 15))


def test_reward_ga_returns_both_controllers_within_bounds(rng):
    config = GameConfig()
    result = reward_ga.train(config, GAConfig(iterations=5, population=16, plays=100), rng)
    for role, limit in enumerate(config.steer_limits):
        low, high = parameter_bounds(limit)
        assert np.all((result.best[role] >= low) & (result.best[role] <= high))
    assert result.best_fitness.shape == (5, 2)


def tiny_config(seed=0):
    return with_overrides(preset("quick", seed=seed), {
        "qlambda.episodes": 15, "qlambda.max_plays": 400, "stage1.iterations": 10, "stage1.population": 20,
        "stage2.iterations": 5, "stage2.population": 10, "stage2.plays": 200,
        "reward_ga.iterations": 5, "reward_ga.population": 10, "reward_ga.plays": 200, "eval_plays": 600})


def assert_report_shows_this_run(out):
    """report.md's "this run" column holds this run's own numbers from results.json (not the paper's constants)."""
    saved = json.loads((out / "results.json").read_text())
    report = (out / "report.md").read_text()
    # the last cell of every table row: where report.md puts this run's figure
    this_run = [line.strip().strip("|").split("|")[-1].strip() for line in report.splitlines()
                if line.startswith("|") and not line.startswith("|---")]

    def shown(text):
        assert text in this_run, f"{text!r} (from results.json) is not in report.md's this-run column {this_run}"

    def seconds(value):
        return "escape (no capture)" if value is None else f"{value:.2f} s"

    for role in ("pursuer", "evader"):
        shown(f"{saved['q_norm_final'][role]:.1f}")
        low, high = saved["q_range"][role]
        shown(f"[{low:.2f}, {high:.2f}]")
    times = saved["learning_time_s"]
    for key in ("phase1", "stage1", "stage1_validation", "stage2", "reward_ga"):
        shown(f"{times[key]:.2f} s")
    shown(f"{times['phase1'] + times['stage1'] + times['stage1_validation'] + times['stage2']:.2f} s")
    for name in ("classical", "qlambda", "reward_ga", "qlbgfc"):
        shown(seconds(saved["capture_time_s"][name]))
    gaps = saved["path_gap_to_classical_m"]
    shown(min(gaps, key=gaps.get))
    for name, gap in gaps.items():
        assert f"{name} {gap:.2f}" in report
    assert f"seed {saved['seed']}" in report and f"`{saved['scale']}`" in report


def test_reproduce_writes_every_output_and_the_documented_results(tmp_path):
    config = tiny_config()
    results = run(config, tmp_path, log=lambda *a: None)
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["mode"] == "kinematic" and saved["scale"] == "quick" and saved["seed"] == 0
    assert set(saved["capture_time_s"]) == {"classical", "qlambda", "reward_ga", "qlbgfc"}
    assert saved["capture_time_s"]["classical"] == pytest.approx(18.36, abs=0.05)
    assert set(saved["learning_time_s"]) == {"phase1", "stage1", "stage1_validation", "stage2", "reward_ga"}
    assert set(saved["q_norm_final"]) == {"pursuer", "evader"} and set(saved["q_range"]) == {"pursuer", "evader"}
    for name in ["config.json", "report.md", "tables.md", "trajectories.npz", "history/phase1.npz",
                 "figures/fig5_pursuer_mfs.png", "figures/fig6_evader_mfs.png", "figures/fig7_paths_qlambda.png",
                 "figures/fig8_paths_techniques.png", "figures/fig9_q_norm.png", "figures/fig10_q_range.png",
                 "policies/qlambda_pursuer.json", "policies/qlbgfc_evader.json", "policies/reward_ga_pursuer.json"]:
        assert (tmp_path / name).is_file(), name
    assert_report_shows_this_run(tmp_path)
    assert "Table II" in (tmp_path / "tables.md").read_text()
    assert json.loads((tmp_path / "config.json").read_text())["qlambda"]["episodes"] == 15
    assert results["q_norm_final"] == saved["q_norm_final"]


def test_same_seed_gives_the_same_results_timings_aside(tmp_path):
    def strip(path):
        data = json.loads(path.read_text())
        data.pop("learning_time_s")
        return data
    run(tiny_config(seed=4), tmp_path / "a", log=lambda *a: None)
    run(tiny_config(seed=4), tmp_path / "b", log=lambda *a: None)
    assert strip(tmp_path / "a" / "results.json") == strip(tmp_path / "b" / "results.json")
    a = np.load(tmp_path / "a" / "trajectories.npz")
    b = np.load(tmp_path / "b" / "trajectories.npz")
    for key in a.files:
        np.testing.assert_array_equal(a[key], b[key])
