"""The comparison study: statistics from known samples, numbers from the job files, resume."""
import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pe_mujoco.core.files import jsonable
from pe_mujoco.study import metrics as stats
from pe_mujoco.study.pipeline import driver
from pe_mujoco.study.pipeline import techniques as tech
from pe_mujoco.study.runs import jobs
from pe_mujoco.study.studies import compare

TINY = {"qlambda.episodes": 6, "qlambda.max_plays": 200, "stage1.iterations": 4, "stage1.population": 8, "stage1.plays": 80,
        "stage2.iterations": 2, "stage2.population": 6, "stage2.plays": 80, "reward_ga.iterations": 2,
        "reward_ga.population": 6, "reward_ga.plays": 80}
KINEMATIC_TWICE = ("kinematic", "kinematic")


@pytest.mark.parametrize("dof, expected", [(1, 12.706), (2, 4.303), (4, 2.776), (9, 2.262), (29, 2.045),
                                           (40, 2.021), (60, 2.000), (120, 1.980)])
def test_t_quantiles_match_the_tables(dof, expected):
    assert stats.t_quantile_975(dof) == pytest.approx(expected, abs=1.5e-3)


def test_confidence_interval_from_known_samples():
    result = stats.mean_ci([1.0, 2.0, 3.0, 4.0, 5.0, float("nan")])
    half = 2.776445 * math.sqrt(2.5) / math.sqrt(5)
    assert result["n"] == 5 and result["mean"] == 3.0
    assert result["half_width"] == pytest.approx(half, rel=1e-3)
    assert result["ci95"] == pytest.approx([3.0 - half, 3.0 + half], rel=1e-3)
    assert stats.mean_ci([np.nan])["mean"] is None and stats.mean_ci([2.0])["half_width"] is None


def test_capture_rate_from_known_outcomes():
    assert stats.capture_rate([12.0, np.nan, 30.5, np.nan]) == {"captured": 2, "escaped": 2, "failed": 0, "games": 4,
                                                                "rate": 0.5}


def test_evaluation_starts_are_the_paper_start_and_a_grid():
    starts = compare.evaluation_starts()
    assert starts.shape == (25, 2) and tuple(starts[0]) == (6.0, 7.0)
    np.testing.assert_allclose(sorted(set(np.round(np.hypot(*starts[1:].T), 9))), [4.0, 8.0, 12.0])


def test_divergence_of_identical_trajectories_is_zero(rng):
    trajectory = rng.normal(size=(11, 3, 2, 3))
    means, maxima = stats.path_distance_while_both_play(trajectory, np.array([10, 4, 7]), trajectory.copy(), np.array([10, 4, 7]))
    assert np.all(means == 0) and np.all(maxima == 0)
    shifted = trajectory.copy()
    shifted[..., 0] += 0.5
    means, maxima = stats.path_distance_while_both_play(trajectory, np.array([10, 4, 7]), shifted, np.array([10, 4, 7]))
    np.testing.assert_allclose(means, 0.5)
    np.testing.assert_allclose(maxima, 0.5)


def strip_times(results):
    results = json.loads(json.dumps(results))
    results.pop("learning_time_s")
    return results


@pytest.fixture(scope="module")
def kinematic_study(tmp_path_factory):
    out = tmp_path_factory.mktemp("study")
    results = compare.run(out, seeds=2, scale="quick", workers=1, horizon_s=15.0, overrides=TINY,
                          modes=KINEMATIC_TWICE, log=lambda *a: None)
    return out, results


def test_study_numbers_are_computed_from_the_job_files(kinematic_study):
    out, results = kinematic_study
    pooled = []
    for seed in range(2):
        data = json.loads((out / "jobs" / f"eval_kinematic_s{seed}" / "result.json").read_text())
        pooled += data["self_play"]["qlbgfc@kinematic"]
    pooled = np.array(pooled, dtype=float)
    entry = results["summary"]["kinematic"]["qlbgfc@kinematic"]
    assert entry["games"] == 50 and entry["captured"] == int(np.isfinite(pooled).sum())
    assert entry["capture_time_s"] == stats.mean_ci(pooled)
    classical = results["summary"]["kinematic"]["classical"]
    if entry["capture_time_s"]["mean"] is not None:
        assert entry["gap_to_classical_s"] == pytest.approx(entry["capture_time_s"]["mean"] - classical["capture_time_s"]["mean"])
    assert set(results["summary"]["kinematic"]) == {"classical", "qlambda@kinematic", "reward_ga@kinematic", "qlbgfc@kinematic"}
    assert set(results["cross_play"]["kinematic"]) == {f"{p}_vs_{e}" for p in tech.NAMES for e in tech.NAMES}
    cross = []
    for seed in range(2):
        cross += json.loads((out / "jobs" / f"eval_kinematic_s{seed}" / "result.json").read_text())["cross_play"]["qlbgfc_vs_classical"]
    assert results["cross_play"]["kinematic"]["qlbgfc_vs_classical"]["captured"] == int(np.isfinite(np.array(cross, dtype=float)).sum())
    assert set(results["learning_time_s"]) == {"qlbgfc@kinematic", "reward_ga@kinematic"}
    assert set(results["learning_time_s"]["qlbgfc@kinematic"]) == {"phase1", "stage1", "stage1_validation", "stage2"}
    assert len(results["learning_curves"]["qlbgfc@kinematic"]["q_norm"]) == 2          # one curve per seed
    assert (out / "report.md").read_text().startswith("# Ideal vs physics")
    assert (out / "figures" / "cross_play.png").is_file()


def test_a_training_job_is_the_driver_on_the_jobs_configuration(kinematic_study):
    out, _ = kinematic_study
    config = compare.study_config("quick", 1, "kinematic", TINY)
    expected = driver.train("qlbgfc", config)
    for role, name in enumerate(("pursuer", "evader")):
        saved = json.loads((out / "jobs" / "train_qlbgfc_kinematic_s1" / f"qlbgfc_{name}.json").read_text())["params"]
        np.testing.assert_array_equal(np.array(saved), expected.stage2.best[role])
        table = json.loads((out / "jobs" / "train_qlbgfc_kinematic_s1" / f"qlambda_{name}.json").read_text())["q_table"]
        np.testing.assert_array_equal(np.array(table), expected.phase1.q_tables[role])
    assert (out / "jobs" / "train_qlbgfc_kinematic_s1" / "checkpoint" / "stage2.npz").is_file()


def test_a_repeated_mode_is_two_separate_evaluations_and_their_divergence_is_measured(kinematic_study, tmp_path):
    out, results = kinematic_study
    for seed in range(2):                                    # two evaluation jobs per seed, each its own files
        first, second = out / "jobs" / f"eval_kinematic_s{seed}", out / "jobs" / f"eval_kinematic_s{seed}_r1"
        assert json.loads((second / "result.json").read_text())["repeat"] == 1
        assert (first / "trajectories.npz").is_file() and (second / "trajectories.npz").is_file()
        assert (first / "trajectories.npz").stat().st_ino != (second / "trajectories.npz").stat().st_ino
    assert set(results["divergence"]) == {"classical", "qlambda@kinematic", "reward_ga@kinematic", "qlbgfc@kinematic"}
    for entry in results["divergence"].values():              # the kinematic evaluation is deterministic
        assert entry["mean_m"]["mean"] == 0.0 and entry["max_m"] == 0.0
    # the aggregate does read the second evaluation: shift its QLBGFC paths by 0.5 m and it sees 0.5 m
    copy = tmp_path / "study"
    shutil.copytree(out, copy)
    for seed in range(2):
        path = copy / "jobs" / f"eval_kinematic_s{seed}_r1" / "trajectories.npz"
        data = dict(np.load(path))
        data["qlbgfc@kinematic"] = data["qlbgfc@kinematic"].copy()
        data["qlbgfc@kinematic"][..., 0] += 0.5
        np.savez(path, **data)
    train = [json.loads(p.read_text()) for p in sorted(copy.glob("jobs/train_*/result.json"))]
    evaluations = [json.loads(p.read_text()) for p in sorted(copy.glob("jobs/eval_*/result.json"))]
    shifted = compare.aggregate(copy, 2, train, evaluations, modes=KINEMATIC_TWICE, techniques=tech.NAMES)
    assert shifted["divergence"]["qlbgfc@kinematic"]["mean_m"]["mean"] == pytest.approx(0.5, abs=1e-6)
    assert shifted["divergence"]["qlbgfc@kinematic"]["max_m"] == pytest.approx(0.5, abs=1e-6)
    assert shifted["divergence"]["reward_ga@kinematic"]["max_m"] == 0.0
    # and a fresh evaluation of the same controllers gives the saved numbers again
    again = compare.eval_job(tmp_path, study=str(out), config=compare.study_config("quick", 1, "kinematic", TINY, None, 150).to_dict(),
                             train_modes=["kinematic"])
    saved = json.loads((out / "jobs" / "eval_kinematic_s1" / "result.json").read_text())
    assert jsonable(again["self_play"]) == saved["self_play"] and jsonable(again["cross_play"]) == saved["cross_play"]


def test_a_resumed_study_gives_the_same_results_as_an_uninterrupted_one(kinematic_study, tmp_path):
    _, uninterrupted = kinematic_study
    train, _ = compare.study_jobs(tmp_path, 2, "quick", 150, TINY, None, modes=KINEMATIC_TWICE)
    jobs.run_jobs(train[:1], tmp_path, workers=1)                  # "interrupted" after one job
    assert jobs.is_done(tmp_path, train[0]) and not jobs.is_done(tmp_path, train[1])
    finished = (tmp_path / "jobs" / train[0].name / "result.json").stat().st_mtime_ns
    resumed = compare.run(tmp_path, seeds=2, scale="quick", workers=1, horizon_s=15.0, overrides=TINY,
                          modes=KINEMATIC_TWICE, log=lambda *a: None)
    assert (tmp_path / "jobs" / train[0].name / "result.json").stat().st_mtime_ns == finished   # not redone
    assert strip_times(resumed) == strip_times(uninterrupted)


def test_bad_study_arguments_are_refused_before_anything_is_removed(kinematic_study):
    out, _ = kinematic_study
    before = sorted(p.name for p in (out / "jobs").iterdir())
    for kwargs, message in ((dict(workers=0), "jobs must be"), (dict(backend="slurm"), "backend must be"),
                            (dict(address="x:1"), "--address goes with"), (dict(techniques=["magic"]), "unknown technique"),
                            (dict(modes=("ideal",)), "modes must be"), (dict(seeds=0), "seeds must be")):
        with pytest.raises(ValueError, match=message):
            compare.run(out, **{"seeds": 2, "overrides": TINY, "resume": False, "log": lambda *a: None, **kwargs})
    assert sorted(p.name for p in (out / "jobs").iterdir()) == before


def test_cli_compare_in_both_modes_at_a_tiny_scale(tmp_path):
    sets = [arg for key, value in TINY.items() for arg in ("--set", f"{key}={value}")]
    result = subprocess.run([sys.executable, "-m", "pe_mujoco", "compare", "--out", str(tmp_path), "--seeds", "1",
                             "--horizon", "10", "--jobs", "2", "--quiet", *sets], capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["modes"] == ["kinematic", "physics"]
    assert set(results["summary"]["physics"]) == {"classical", *(f"{t}@{m}" for t in tech.LEARNED for m in ("kinematic", "physics"))}
    assert results["divergence"]["classical"]["max_m"] > 0          # physics is not the integrator
    paths = np.load(tmp_path / "paths.npz")
    assert {"kinematic/qlbgfc@kinematic", "physics/qlbgfc@kinematic", "physics/classical"} <= set(paths.files)
    for name in ("paths_ideal_vs_physics.png", "capture_time_ci.png", "cross_play.png", "learning_curves.png"):
        assert (tmp_path / "figures" / name).is_file()
    # the figures and report redraw from results.json alone
    for name in ("report.md", "figures/cross_play.png"):
        (tmp_path / name).unlink()
    redraw = subprocess.run([sys.executable, "experiments/compare_figures.py", str(tmp_path)], capture_output=True, text=True,
                            timeout=300, cwd=Path(__file__).parents[1])
    assert redraw.returncode == 0, redraw.stderr
    assert (tmp_path / "report.md").read_text().startswith("# Ideal vs physics")
    assert (tmp_path / "figures" / "cross_play.png").is_file()


def test_a_capture_rate_comes_with_its_interval_over_the_seeds():
    from pe_mujoco.study.studies.compare import _capture_summary
    nan = float("nan")
    runs = [{"self_play": {"qlbgfc@kinematic": [1.0, nan, 2.0]}},                    # seed 0: 2 of 3 captured
            {"self_play": {"qlbgfc@kinematic": [nan, nan, nan, 3.0]},                # seed 1: 1 of 3 (one failed)
             "failed": {"qlbgfc@kinematic": [False, True, False, False]}}]
    entry = _capture_summary(runs, "self_play", "qlbgfc@kinematic")
    assert (entry["captured"], entry["escaped"], entry["failed"], entry["rate"]) == (3, 3, 1, 0.5)
    over = entry["rate_over_seeds"]
    # mean of 2/3 and 1/3; half-width t(0.975, 1 dof) = 12.706 x sample std (1/3 / sqrt 2) / sqrt 2
    assert over["n"] == 2 and over["mean"] == pytest.approx(0.5)
    assert over["half_width"] == pytest.approx(12.7062 * (1 / 3) / 2, rel=1e-4)
    assert entry["captured_per_seed"] == [2, 1]
