"""`reproduce --seeds K` (pe_mujoco.study.studies.seeds) and the GA stages' controller selection
(GAConfig.select): the held-out evaluation against independent recomputation, summary.json's
layout, resume of a multi-seed run, validation selection, and a quick-scale regression over seeds."""
import dataclasses
import json
import math

import numpy as np
import pytest

from pe_mujoco import BatchedGame, GameConfig, preset
from pe_mujoco.control.policies import ClassicalPolicy, FuzzyPolicy
from pe_mujoco.control.rollout import play_games
from pe_mujoco.core.config import EVADER, PURSUER, ConfigError, GAConfig, with_overrides
from pe_mujoco.learn import qlbgfc, reward_ga
from pe_mujoco.learn.coevolution import VALIDATION_SEED, capture_time_fitness, select_controllers, validation_starts
from pe_mujoco.study.pipeline.techniques import LABELS
from pe_mujoco.study.studies import seeds

TECHNIQUES = ("classical", "qlambda", "reward_ga", "qlbgfc")


def pursuit_flc(consequents):
    """MFs at -1, 0, 1 (sigma 0.4) on both inputs; K by MF of delta (rows)."""
    return np.array([-1.0, 0.0, 1.0, -1.0, 0.0, 1.0] + [0.4] * 6 + list(np.repeat(consequents, 3)))


# --- GAConfig.select ------------------------------------------------------------------------------
@pytest.mark.parametrize("field, value", [("select", "best"), ("select", None), ("candidates", 0),
                                          ("validation_starts", 0), ("candidates", 2.5)])
def test_ga_selection_parameters_are_validated_naming_the_parameter(field, value):
    with pytest.raises(ConfigError, match=field):
        GAConfig(iterations=1, population=4, **{field: value})
    with pytest.raises(ConfigError, match=field):
        with_overrides(preset("quick"), {f"stage2.{field}": value})


def test_select_error_lists_the_options_and_the_sections():
    with pytest.raises(ConfigError) as error:
        with_overrides(preset("quick"), {"stage2.select": "first"})
    text = str(error.value)
    assert "stage2.select" in text and "'validation'" in text and "'last'" in text and "'first'" in text


def test_every_ga_stage_defaults_to_the_documented_selection():
    config = preset("paper")
    for stage in (config.stage1, config.stage2, config.reward_ga):
        assert stage.select in ("validation", "last")
        assert stage.select == GAConfig(iterations=1, population=2).select


# --- select_controllers ---------------------------------------------------------------------------
def mean_capture_times(game_config, pursuers, evaders, starts, plays):
    """Independent recomputation: each pursuer row against each evader row, the plain game loop,
    escapes at the horizon; returns (pursuer means over evaders and starts, evader means)."""
    k_p, k_e = len(pursuers), len(evaders)
    times = np.zeros((k_p, k_e, len(starts)))
    game = BatchedGame(game_config, 1)
    for i in range(k_p):
        for j in range(k_e):
            for v, start in enumerate(starts):
                rollout = play_games(game, FuzzyPolicy(PURSUER, pursuers[i], game_config),
                                     FuzzyPolicy(EVADER, evaders[j], game_config), start, plays, fused=False)
                times[i, j, v] = rollout.capture_time[0] if rollout.captured[0] else plays * game_config.control_period
    return times.mean(axis=(1, 2)), times.mean(axis=(0, 2))


def test_validation_picks_a_candidate_at_least_as_good_as_row_0_on_the_validation_starts():
    config = GameConfig()
    circling, good, lazy = pursuit_flc([0.5, 0.5, 0.5]), pursuit_flc([-0.5, 0.0, 0.5]), pursuit_flc([-0.1, 0.0, 0.1])
    pursuers = np.array([circling, lazy, good, circling])            # row 0 circles: it never captures
    evaders = np.array([pursuit_flc([0.0, 0.0, 0.0]), pursuit_flc([0.2, 0.2, 0.2]), pursuit_flc([-0.2, -0.2, -0.2])])
    ga = GAConfig(iterations=1, population=4, plays=600, candidates=3, validation_starts=3)
    chosen, scores = select_controllers([pursuers, evaders], config, ga, capture_time_fitness(60.0), (True, False))
    starts = validation_starts(BatchedGame(config, 1), 3)
    expected_p, expected_e = mean_capture_times(config, pursuers[:3], evaders[:3], starts, 600)
    np.testing.assert_allclose(scores[PURSUER], expected_p, atol=1e-9)
    np.testing.assert_allclose(scores[EVADER], expected_e, atol=1e-9)
    assert chosen[PURSUER] == int(np.argmin(expected_p)) == 2          # the good pursuer, not row 0
    assert scores[PURSUER][chosen[PURSUER]] < scores[PURSUER][0]
    assert chosen[EVADER] == int(np.argmax(expected_e))
    assert scores[EVADER][chosen[EVADER]] >= scores[EVADER][0]


def test_validation_keeps_row_0_on_a_tie_and_last_is_row_0():
    config = GameConfig()
    same = np.array([pursuit_flc([-0.5, 0.0, 0.5])] * 4)
    evaders = np.array([pursuit_flc([0.0, 0.0, 0.0])] * 4)
    ga = GAConfig(iterations=1, population=4, plays=200, candidates=4, validation_starts=2)
    chosen, scores = select_controllers([same, evaders], config, ga, capture_time_fitness(20.0), (True, False))
    assert list(chosen) == [0, 0] and scores.shape == (2, 4)
    chosen, scores = select_controllers([same, evaders], config, dataclasses.replace(ga, select="last"),
                                        capture_time_fitness(20.0), (True, False))
    assert list(chosen) == [0, 0] and scores is None


def test_validation_starts_are_the_training_distribution_from_their_own_stream():
    config = GameConfig()
    starts = validation_starts(BatchedGame(config, 1), 500)
    radius = np.hypot(starts[:, 0], starts[:, 1])
    assert radius.min() >= 2.0 and radius.max() <= 10.0
    assert np.ptp(np.arctan2(starts[:, 1], starts[:, 0])) > 6.0
    np.testing.assert_array_equal(starts, validation_starts(BatchedGame(config, 1), 500))
    held = seeds.heldout_starts(config)
    assert held.shape == (seeds.HELDOUT_STARTS, 2) and seeds.HELDOUT_SEED != VALIDATION_SEED
    assert not np.isin(held[:, 0], starts[:, 0]).any()                 # different streams, no shared start


@pytest.mark.parametrize("train", ["stage2", "reward_ga"])
def test_selection_does_not_change_training_only_the_reported_pair(train, rng):
    config = GameConfig()
    ga = GAConfig(iterations=4, population=12, plays=150, candidates=4, validation_starts=3)
    runs = {}
    for option in ("validation", "last"):
        generator = np.random.default_rng(7)
        if train == "stage2":
            start = qlbgfc.Stage1Result([np.random.default_rng(1).uniform(-1, 1, (12, 21)) * 0.5 + pursuit_flc([0, 0, 0]),
                                         np.random.default_rng(2).uniform(-1, 1, (12, 21)) * 0.5 + pursuit_flc([0, 0, 0])],
                                        np.zeros((1, 2)))
            runs[option] = qlbgfc.stage2(start, config, dataclasses.replace(ga, select=option), generator)
        else:
            runs[option] = reward_ga.train(config, dataclasses.replace(ga, select=option), generator)
    for role in (PURSUER, EVADER):
        np.testing.assert_array_equal(runs["validation"].populations[role], runs["last"].populations[role])
        np.testing.assert_array_equal(runs["last"].best[role], runs["last"].populations[role][0])
        np.testing.assert_array_equal(runs["validation"].best[role],
                                      runs["validation"].populations[role][runs["validation"].chosen[role]])
    assert runs["validation"].validation_scores.shape == (2, 4)
    assert max(runs["validation"].chosen) < 4                           # only ranked parents are candidates (6 here)


# --- the held-out evaluation ----------------------------------------------------------------------
def test_outcome_counts_escapes_in_the_rate_and_leaves_failed_games_out():
    times = [10.0, float("nan"), 20.0, float("nan")]
    entry = seeds.outcome(times, failed=[False, False, False, True])
    assert entry["capture_rate"] == pytest.approx(2 / 3) and entry["capture_time_mean_s"] == pytest.approx(15.0)
    assert (entry["captured"], entry["escaped"], entry["failed"], entry["games"]) == (2, 1, 1, 4)
    assert seeds.outcome([float("nan")] * 3)["capture_time_mean_s"] is None


def test_heldout_evaluation_matches_a_recomputation_game_by_game():
    config = with_overrides(preset("quick"), {"eval_plays": 400})
    starts = seeds.heldout_starts(config.game, 12)
    classical = (ClassicalPolicy(PURSUER, config.game), ClassicalPolicy(EVADER, config.game))
    evader = np.array(pursuit_flc([1.0, 1.0, 1.0]))                     # turns hard one way: not a flee
    fuzzy = (FuzzyPolicy(PURSUER, pursuit_flc([-0.5, 0.0, 0.5]), config.game), FuzzyPolicy(EVADER, evader, config.game))
    heldout, times, gaps = seeds.evaluate_heldout(config, {"classical": classical, "fuzzy": fuzzy}, starts)
    assert list(heldout) == ["classical_vs_classical", "classical_vs_fuzzy", "fuzzy_vs_classical", "fuzzy_vs_fuzzy"]
    game = BatchedGame(config.game, 1)
    for key, (pursuer, evader_policy) in {"classical_vs_fuzzy": (classical[0], fuzzy[1]),
                                          "fuzzy_vs_classical": (fuzzy[0], classical[1])}.items():
        expected = []
        for start in starts:
            rollout = play_games(game, pursuer, evader_policy, start, 400, fused=False)
            expected.append(rollout.capture_time[0])
        np.testing.assert_allclose(times[key], expected, equal_nan=True)
        finite = np.isfinite(expected)
        assert heldout[key]["capture_rate"] == pytest.approx(finite.mean())
        assert heldout[key]["games"] == 12 and heldout[key]["escaped"] == int((~finite).sum())
    # a fleeing classical evader from 2-10 m is caught by the classical pursuer in about D/(Vp - Ve),
    # plus at most a half turn at the pursuer's least radius R/tan(0.5) when the evader starts behind it
    d, t = np.hypot(starts[:, 0], starts[:, 1]), np.array(times["classical_vs_classical"])
    half_turn = math.pi * config.game.pursuer_min_turn_radius / config.game.pursuer_speed
    assert np.all(t >= 0.8 * d / 0.5) and np.all(t <= d / 0.5 + half_turn + 1.0)
    assert np.median(t / (d / 0.5)) == pytest.approx(1.0, abs=0.1)
    assert gaps["fuzzy"] > 0


# --- the multi-seed study -------------------------------------------------------------------------
TINY = {"qlambda.episodes": 8, "qlambda.max_plays": 300, "stage1.iterations": 6, "stage1.population": 12,
        "stage2.iterations": 4, "stage2.population": 8, "stage2.plays": 150, "stage2.candidates": 3,
        "stage2.validation_starts": 3, "stage1.candidates": 3, "stage1.validation_starts": 2, "stage1.plays": 150,
        "reward_ga.iterations": 4, "reward_ga.population": 8, "reward_ga.plays": 150, "reward_ga.candidates": 3,
        "reward_ga.validation_starts": 3, "eval_plays": 500}


def strip_timings(summary):
    summary = json.loads(json.dumps(summary))
    for entry in summary["per_seed"]:
        entry.pop("learning_time_s", None)
        entry.pop("wall_time_s", None)
    return summary


def test_multi_seed_run_writes_the_documented_summary_and_resumes(tmp_path):
    out = tmp_path / "study"
    summary = seeds.run(out, seeds=2, scale="quick", overrides=TINY, workers=1, log=lambda *a: None)
    saved = json.loads((out / "summary.json").read_text())
    assert saved["seeds"] == [0, 1] and [e["seed"] for e in saved["per_seed"]] == [0, 1]
    keys = {f"{p}_vs_{e}" for p in TECHNIQUES for e in (*TECHNIQUES, "sharp-turn")}
    for entry in saved["per_seed"]:
        assert set(entry["capture_time_s"]) == set(TECHNIQUES)
        assert set(entry["heldout"]) == keys
        for value in entry["heldout"].values():
            assert {"capture_rate", "capture_time_mean_s"} <= set(value) and value["games"] == seeds.HELDOUT_STARTS
        # per seed: today's outputs, and the figures equal to that seed's own files
        folder = out / f"seed_{entry['seed']}"
        results = json.loads((folder / "results.json").read_text())
        assert entry["capture_time_s"] == results["capture_time_s"]
        held = json.loads((folder / "heldout.json").read_text())
        for key in keys:
            t = np.array(held["capture_time_s"][key], dtype=float)
            assert entry["heldout"][key]["capture_rate"] == pytest.approx(np.isfinite(t).mean())
        assert (folder / "report.md").read_text().count("Across 2 seeds") == 1
    # the classical pair from the held-out starts: seed-independent, and a flee is caught in about D/(Vp - Ve)
    rates = [e["heldout"]["classical_vs_classical"] for e in saved["per_seed"]]
    assert rates[0] == rates[1] and rates[0]["capture_rate"] == 1.0
    fixed = [e["heldout"]["classical_vs_sharp-turn"] for e in saved["per_seed"]]   # no learner in it: seed-independent
    assert fixed[0] == fixed[1] and fixed[0]["games"] == seeds.HELDOUT_STARTS
    d = np.hypot(*np.array(held["starts"]).T)
    half_turn = math.pi * GameConfig().pursuer_min_turn_radius / GameConfig().pursuer_speed   # a start behind the pursuer
    assert np.mean(d / 0.5) < rates[0]["capture_time_mean_s"] < np.mean(d / 0.5) + half_turn
    agg = saved["aggregate"]
    for key in keys:
        values = [e["heldout"][key]["capture_rate"] for e in saved["per_seed"]]
        assert agg["heldout"][key]["capture_rate"]["mean"] == pytest.approx(np.mean(values))
        assert agg["heldout"][key]["capture_rate"]["min"] == min(values)
    for name in TECHNIQUES:
        values = [e["capture_time_s"][name] for e in saved["per_seed"]]
        assert agg["capture_time_s"][name]["escapes"] == sum(v is None for v in values)
    for option in ("validation", "last"):
        assert set(agg["selection"][option]) == set(seeds.SELECTION_KEYS)
    text = (out / "summary.md").read_text()
    assert text.startswith("# Across 2 seeds")
    lead = text.split("## ")[0]                                        # the headline comes before every table
    rates = sorted(round(100 * e["heldout"]["qlbgfc_vs_classical"]["capture_rate"]) for e in saved["per_seed"])
    span = f"{rates[0]}%" if rates[0] == rates[1] else f"{rates[0]}%–{rates[1]}%"
    assert f"QLBGFC** pursuer captures the classical evader from {span} of the 200 held-out starts in each of the 2 seeds" in lead
    assert "Against the sharp-turn evader, which no technique trains against" in lead
    assert "| pursuer \\ evader | " + " | ".join(LABELS[t] for t in TECHNIQUES) + " | sharp-turn |" in text
    assert "D₀/(V_p − V_e)" in text and "`select = validation` against `last`" in text

    # resume: a finished seed job is kept as it is, an unfinished one is continued
    kept = out / "jobs" / "seed_0" / "result.json"
    stamp = kept.stat().st_mtime_ns
    (out / "jobs" / "seed_1" / "result.json").unlink()
    (out / "summary.json").unlink()
    resumed = seeds.run(out, seeds=2, scale="paper", overrides={}, workers=1, log=lambda *a: None, resume=True)
    assert kept.stat().st_mtime_ns == stamp                            # not rerun
    assert strip_timings(resumed) == strip_timings(summary)            # and the saved settings, not paper, were used
    # a fresh run moves the earlier outputs aside instead of reusing them
    seeds.run(out, seeds=1, scale="quick", overrides=TINY, workers=1, log=lambda *a: None)
    assert json.loads((out / "summary.json").read_text())["seeds"] == [0]
    assert any(p.name.startswith("previous-") and (p / "seed_1").is_dir() for p in out.iterdir())


def test_multi_seed_run_refuses_bad_arguments_before_any_work(tmp_path):
    with pytest.raises(ValueError, match="seeds"):
        seeds.run(tmp_path / "a", seeds=0)
    with pytest.raises(ValueError, match="backend"):
        seeds.run(tmp_path / "a", seeds=1, backend="slurm")
    with pytest.raises(FileNotFoundError, match="seeds.json"):
        seeds.run(tmp_path / "b", seeds=1, resume=True)
    assert not (tmp_path / "a").exists()


def test_cli_reproduce_seeds_arguments(tmp_path, capsys):
    from pe_mujoco.cli import main
    assert main(["reproduce", "--out", str(tmp_path / "x"), "--jobs", "2"]) == 2
    assert "--seeds" in capsys.readouterr().err
    for seed in ("3", "0"):                                            # an explicit --seed, even 0, is refused
        assert main(["reproduce", "--out", str(tmp_path / "x"), "--seeds", "2", "--seed", seed]) == 2
        assert "--seed N is for one run" in capsys.readouterr().err
    assert main(["reproduce", "--out", str(tmp_path / "x"), "--seeds", "0"]) == 2
    assert "--seeds" in capsys.readouterr().err
    assert main(["reproduce", "--out", str(tmp_path / "x"), "--seeds", "2", "--set", "stage2.select=first"]) == 2
    assert "select" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


# --- regression over seeds ------------------------------------------------------------------------
# QLBGFC (phase 1, stages 1 and 2) at the paper's budgets, the reward-based GA not trained: the cheap
# part of the paper scale (~10-40 s a seed here). Measured on the 200 held-out starts against the
# classical evader: 100% in each of 10 seeds of `reproduce --seeds 10` and of 4 seeds at these
# budgets; at the quick scale, or with half of stage 2, the pursuer fails outright in some seeds
# (0-1% of the starts; the failure is all or nothing), which is what the floor catches, with room
# for a few hard starts.
REGRESSION_FLOOR = 0.9
REGRESSION = {"qlambda.episodes": 1000, "qlambda.max_plays": 6000, "stage1.iterations": 300, "stage1.population": 200,
              "stage1.plays": 600, "stage2.iterations": 200, "stage2.population": 100, "stage2.plays": 600,
              "eval_plays": 1000}


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_learned_pursuer_captures_the_classical_evader_from_held_out_starts_in_every_seed(seed):
    from pe_mujoco.study.pipeline import driver
    config = with_overrides(preset("quick", seed=seed), REGRESSION)
    trained = {"qlbgfc": driver.train("qlbgfc", config)}
    pursuer, _ = driver.policies_of("qlbgfc", trained, config)
    heldout, times, _ = seeds.evaluate_heldout(config, {"qlbgfc": (pursuer, ClassicalPolicy(EVADER, config.game))},
                                               seeds.heldout_starts(config.game))
    entry = heldout["qlbgfc_vs_qlbgfc"]            # the learned pursuer against the classical evader here
    assert entry["games"] == 200 and entry["failed"] == 0
    assert entry["capture_rate"] >= REGRESSION_FLOOR, f"seed {seed}: {entry}"
    # and about as fast as the classical pursuer (14.8 s on these starts): not a lucky slow chase
    assert entry["capture_time_mean_s"] < 1.3 * 14.8
