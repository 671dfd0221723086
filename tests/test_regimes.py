"""`pe-mujoco regimes`: the grid, the probe's physics against the Coulomb bound, the study's files."""
import json
import math

import numpy as np
import pytest

from pe_mujoco.core.config import ConfigError, PhysicsConfig
from pe_mujoco.study import metrics
from pe_mujoco.study.studies import regimes


def test_grid_items_parse_as_json_values():
    assert regimes.parse_grid_item("physics.friction=1.2,0.4,0.1") == ("physics.friction", [1.2, 0.4, 0.1])
    assert regimes.parse_grid_item("physics.steer_rate_limit=null,2") == ("physics.steer_rate_limit", [None, 2])
    with pytest.raises(ValueError, match="KEY=V1,V2"):
        regimes.parse_grid_item("physics.friction")


def test_speed_scale_multiplies_both_speeds_and_physics_keys_reach_the_physics():
    game, physics = regimes.point_configs({"speed_scale": 4, "physics.friction": 0.4, "game.pursuer_wheelbase": 2.0})
    assert (game.pursuer_speed, game.evader_speed) == (4.0, 2.0)           # the ratio 0.5 is kept
    assert physics.friction == 0.4 and game.pursuer_wheelbase == 2.0
    assert physics == PhysicsConfig(friction=0.4)             # regimes run on the default, refined where tyres slide
    _, exact = regimes.point_configs({"physics.preset": "exact", "physics.friction": 0.4})
    assert (exact.timestep, exact.steer_kp, exact.friction) == (0.01, 400.0, 0.4)
    with pytest.raises(ConfigError, match="physics.friction"):
        regimes.point_configs({"physics.friction": -1})
    with pytest.raises(ConfigError, match="unknown grid parameter 'physics.grip'"):
        regimes.point_configs({"physics.grip": 1})


def test_the_probe_holds_at_the_paper_values_and_meets_the_coulomb_bound_on_ice():
    game, physics = regimes.point_configs({})
    paper = regimes.probe(game, physics)
    for role in ("pursuer", "evader"):
        assert paper[role]["radius_ratio"] == pytest.approx(1.0, abs=0.01) and paper[role]["holds"]
    game, physics = regimes.point_configs({"speed_scale": 3, "physics.friction": 0.1})
    ice = regimes.probe(game, physics)
    p = ice["pursuer"]
    assert p["lateral_demand_m_s2"] == pytest.approx(9 * math.tan(0.5), rel=1e-9)     # v^2 tan u / R, R = 1 m
    assert p["demand_over_friction"] > 4 and not p["holds"]
    # at 3 m/s on ice the unlimited drive spins the pursuer out (tests/test_steady.py), stepped finer than 20 ms
    assert p["steady_state"] == "spin-out" and p["slip_deg"] > 45 and p["timestep"] < 0.02
    assert p["wheel_speed_m_s"] > 1.1 * p["speed_achieved"]


def test_path_gap_is_the_mean_of_the_larger_robot_distance():
    paths = np.zeros((4, 1, 2, 3))
    other = paths.copy()
    other[:, 0, 0, 0] = [0.0, 1.0, 2.0, 3.0]            # the pursuer drifts off, the evader does not
    a = {"paths": paths, "plays": np.array([3])}
    b = {"paths": other, "plays": np.array([2])}        # compared over the periods both ran: 0..2
    assert metrics.mean_larger_robot_distance_while_both_play(a, b)[0] == pytest.approx(1.0)


def test_the_path_measures_are_four_different_figures():
    """One pair of games, four answers: the shorter game held at its end or cut off there, both
    robots averaged or the farther one taken."""
    paths = np.zeros((5, 1, 2, 3))                      # 4 plays; game b stops after 2
    other = paths.copy()
    other[:, 0, 0, 0] = [0.0, 1.0, 2.0, 2.0, 2.0]       # b's pursuer drifts 1 m a period, then holds (its end)
    a, b = {"paths": paths, "plays": np.array([4])}, {"paths": other, "plays": np.array([2])}
    pursuer = np.array([0.0, 1.0, 2.0, 2.0, 2.0])       # the pursuers' distance at each period; the evaders' is 0
    held = metrics.mean_path_distance(paths[:, 0], other[:3, 0])          # b's path as recorded: 3 poses
    assert held == pytest.approx(pursuer.mean() / 2)                       # both robots, 5 periods: 0.7
    means, maxima = metrics.path_distance_while_both_play(paths, a["plays"], other, b["plays"])
    assert means[0] == pytest.approx(pursuer[:3].mean() / 2) and maxima[0] == pytest.approx(2.0)   # 0.5 and 2
    assert metrics.mean_larger_robot_distance_while_both_play(a, b)[0] == pytest.approx(pursuer[:3].mean())   # 1.0


def test_a_small_study_writes_points_figures_and_a_reading_and_resumes(tmp_path):
    grid = {"physics.friction": [1.2, 0.1], "speed_scale": [2]}
    study = regimes.run(tmp_path, grid=grid, policies="none", starts=2, horizon_s=6.0, workers=1, log=lambda *a: None)
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["training"] is None and not (tmp_path / "policies").exists()      # --policies none: no training
    assert [p["values"] for p in saved["points"]] == [{"physics.friction": 1.2, "speed_scale": 2},
                                                     {"physics.friction": 0.1, "speed_scale": 2}]
    for point in saved["points"]:
        assert list(point["pairs"]) == ["classical"]
        classical = point["pairs"]["classical"]
        assert set(classical) == {"kinematic", "physics", "gap"}
        assert classical["kinematic"]["capture_rate"]["games"] == 2
    grippy, icy = saved["points"]
    assert icy["pairs"]["classical"]["gap"]["path_gap_m"]["mean"] > grippy["pairs"]["classical"]["gap"]["path_gap_m"]["mean"]
    for name in ("heatmap_gap.png", "heatmap_radius.png", "radius_vs_demand.png"):
        assert (tmp_path / "figures" / name).stat().st_size > 1000
    report = (tmp_path / "report.md").read_text()
    assert "prediction holds" in report and "prediction fails" in report and "μg" in report
    # the steady state at each point: at mu = 1.2 both full-lock circles grip; at mu = 0.1 and 2x the speeds the
    # ideal circles need more than mu g, and the run stepped finer (physics.sliding = refine)
    assert [grippy["probe"][role]["steady_state"] for role in ("pursuer", "evader")] == ["grip", "grip"]
    assert grippy["probe"]["pursuer"]["timestep"] == 0.02 and icy["probe"]["pursuer"]["timestep"] < 0.02
    assert all(icy["probe"][role]["steady_state"] != "grip" for role in ("pursuer", "evader"))
    assert "| steady state |" in report
    job_file = next((tmp_path / "jobs").glob("*/result.json"))
    stamp = job_file.stat().st_mtime_ns
    again = regimes.run(tmp_path, grid=grid, policies="none", starts=2, horizon_s=6.0, workers=1, log=lambda *a: None)
    assert job_file.stat().st_mtime_ns == stamp                     # resumed: the finished point was not rerun
    assert again["points"] == study["points"]
    with pytest.raises(ValueError, match="resumes only with the settings"):     # other settings: refused, not mixed in
        regimes.run(tmp_path, grid=grid, policies="none", starts=3, horizon_s=6.0, workers=1, log=lambda *a: None)


# a training budget small enough for a test: a few episodes, two GA iterations of six
TINY_TRAINING = {"qlambda.episodes": 3, "qlambda.max_plays": 100,
                 **{f"{ga}.{name}": value for ga in ("stage1", "stage2", "reward_ga")
                    for name, value in (("iterations", 2), ("population", 6), ("plays", 50))}}


def test_overrides_split_between_the_points_and_training():
    point, training = regimes.split_overrides({"physics.friction": 0.4, "speed_scale": 2, "game.capture_radius": 0.2,
                                               "stage2.iterations": 5, "qlambda.episodes": 7})
    assert point == {"physics.friction": 0.4, "speed_scale": 2, "game.capture_radius": 0.2}
    assert training == {"game.capture_radius": 0.2, "stage2.iterations": 5, "qlambda.episodes": 7}
    config = regimes.training_config(training, seed=3)
    assert (config.mode, config.scale, config.seed) == ("kinematic", "quick", 3)
    assert config.stage2.iterations == 5 and config.qlambda.episodes == 7 and config.game.capture_radius == 0.2
    assert config.stage1.iterations == 60 and config.reward_ga.population == 30        # the rest: the quick scale


def test_without_policies_the_learned_pairs_are_trained_once_in_kinematic_mode_and_played_at_every_point(tmp_path):
    from pe_mujoco.cli import main
    from pe_mujoco.control import policy_files
    from pe_mujoco.core.config import MODES, RunConfig, preset, with_overrides
    from pe_mujoco.study.pipeline import driver
    from pe_mujoco.study.studies.play import evaluate_pair
    out = tmp_path / "study"
    argv = ["regimes", "--out", str(out), "--grid", "physics.friction=1.2,0.4", "--starts", "2", "--horizon", "10",
            "--jobs", "1", "--quiet"] + [a for key, value in TINY_TRAINING.items() for a in ("--set", f"{key}={value}")]
    assert main(argv) == 0
    saved = json.loads((out / "results.json").read_text())
    assert saved["training"]["mode"] == "kinematic" and saved["training"]["scale"] == "quick"
    # the policies are exactly what the driver trains in kinematic mode at the quick scale with these budgets
    config = with_overrides(preset("quick", seed=0, mode="kinematic"), TINY_TRAINING)
    reference = tmp_path / "reference"
    for trainer in ("qlbgfc", "reward_ga"):
        driver.train(trainer, config).save_policies(reference, config)
    for name in ("qlbgfc", "reward_ga", "qlambda"):
        for role in ("pursuer", "evader"):
            trained = out / "policies" / f"{name}_{role}.json"
            assert json.loads(trained.read_text()) == json.loads((reference / trained.name).read_text())
    # played at every grid point, in both modes, as a game with those files from the study's starts plays
    starts = np.array(saved["starts"])
    for point in saved["points"]:
        assert list(point["pairs"]) == ["classical", "qlbgfc", "reward_ga", "qlambda"]
        paths = np.load(out / "jobs" / regimes.point_name(point["values"]) / "paths.npz")
        for name in ("qlbgfc", "reward_ga", "qlambda"):
            for mode in MODES:
                point_game, point_physics = regimes.point_configs(point["values"])
                config = RunConfig(game=point_game, physics=point_physics, mode=mode, eval_plays=100)    # 10 s
                pair = [policy_files.load_policy(str(out / "policies" / f"{name}_{role}.json"), r, point_game)
                        for r, role in enumerate(("pursuer", "evader"))]
                played = [evaluate_pair(config, *pair, start) for start in starts]
                assert point["pairs"][name][mode]["capture_times_s"] == pytest.approx([t for t, _, _ in played], abs=1e-6)
                path = played[0][1]
                assert paths[f"{name}_{mode}"][: len(path)] == pytest.approx(path.astype(np.float32), abs=1e-4)
    report = (out / "report.md").read_text()
    assert "trained once by this study in kinematic mode" in report and "| qlbgfc |" in report
    assert (out / "figures" / "heatmap_gap_pairs.png").stat().st_size > 1000     # every pair's gap side by side
    # a rerun with --resume continues: neither training nor the points run again
    stamps = {f: f.stat().st_mtime_ns for f in (out / "jobs").glob("*/result.json")}
    assert len(stamps) == 4                                             # two trainings, two points
    assert main([*argv, "--resume"]) == 0
    assert {f: f.stat().st_mtime_ns for f in stamps} == stamps
