"""The comparison study: statistics from known samples, numbers from the job files, resume."""
import json
import math
import subprocess
import sys

import numpy as np
import pytest

from pe_mujoco.study import compare
from pe_mujoco.study import jobs
from pe_mujoco.study import stats

TINY = {"qlambda.episodes": 6, "qlambda.max_plays": 200, "stage1.iterations": 4, "stage1.population": 8,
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
    assert stats.capture_rate([12.0, np.nan, 30.5, np.nan]) == {"captured": 2, "games": 4, "rate": 0.5}


def test_evaluation_starts_are_the_paper_start_and_a_grid():
    starts = compare.evaluation_starts()
    assert starts.shape == (25, 2) and tuple(starts[0]) == (6.0, 7.0)
    np.testing.assert_allclose(sorted(set(np.round(np.hypot(*starts[1:].T), 9))), [4.0, 8.0, 12.0])


def test_divergence_of_identical_trajectories_is_zero(rng):
    trajectory = rng.normal(size=(11, 3, 2, 3))
    means, maxima = compare.trajectory_divergence(trajectory, np.array([10, 4, 7]), trajectory.copy(), np.array([10, 4, 7]))
    assert np.all(means == 0) and np.all(maxima == 0)
    shifted = trajectory.copy()
    shifted[..., 0] += 0.5
    means, maxima = compare.trajectory_divergence(trajectory, np.array([10, 4, 7]), shifted, np.array([10, 4, 7]))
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
        pooled += data["self_play"]["qlbgfc__kinematic"]
    pooled = np.array(pooled, dtype=float)
    entry = results["summary"]["qlbgfc|trained:kinematic|evaluated:kinematic"]
    assert entry["games"] == 50 and entry["captured"] == int(np.isfinite(pooled).sum())
    assert entry["capture_time_s"] == stats.mean_ci(pooled)
    classical = results["summary"]["classical|trained:none|evaluated:kinematic"]
    if entry["capture_time_s"]["mean"] is not None:
        assert entry["gap_to_classical_s"] == pytest.approx(entry["capture_time_s"]["mean"] - classical["capture_time_s"]["mean"])
    assert set(results["cross_play"]["kinematic"]) == {f"{p}|{e}" for p in compare.TECHNIQUES for e in compare.TECHNIQUES}
    assert (out / "report.md").read_text().startswith("# Ideal vs physics")
    assert (out / "figures" / "cross_play.png").is_file()


def test_divergence_is_zero_when_both_modes_are_kinematic(kinematic_study, tmp_path):
    out, results = kinematic_study
    assert results["divergence"]
    for entry in results["divergence"].values():
        assert entry["mean_m"]["mean"] == 0.0 and entry["max_m"] == 0.0
    # and from two separate kinematic evaluations of the same controllers, not one file read twice
    again = compare.eval_job(tmp_path, study=str(out), mode="kinematic", seed=1, scale="quick", horizon_plays=150,
                             overrides=TINY, train_modes=["kinematic"])
    first = np.load(out / "jobs" / "eval_kinematic_s1" / "trajectories.npz")
    second = np.load(tmp_path / "trajectories.npz")
    for key in ("qlbgfc__kinematic", "reward_ga__kinematic", "qlambda__kinematic", "classical__none"):
        means, maxima = compare.trajectory_divergence(first[key], first[f"{key}__plays"], second[key], second[f"{key}__plays"])
        assert means.shape == (25,) and np.all(maxima == 0.0)
    saved = json.loads((out / "jobs" / "eval_kinematic_s1" / "result.json").read_text())["self_play"]["qlbgfc__kinematic"]
    np.testing.assert_array_equal(np.array(again["self_play"]["qlbgfc__kinematic"], dtype=float), np.array(saved, dtype=float))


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


def test_cli_compare_in_both_modes_at_a_tiny_scale(tmp_path):
    sets = [arg for key, value in TINY.items() for arg in ("--set", f"{key}={value}")]
    result = subprocess.run([sys.executable, "-m", "pe_mujoco", "compare", "--out", str(tmp_path), "--seeds", "1",
                             "--horizon", "10", "--jobs", "2", "--quiet", *sets], capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["modes"] == ["kinematic", "physics"]
    assert "classical|trained:none" in results["divergence"]
    assert results["divergence"]["classical|trained:none"]["max_m"] > 0          # physics is not the integrator
    for name in ("paths_ideal_vs_physics.png", "capture_time_ci.png", "cross_play.png", "learning_curves.png"):
        assert (tmp_path / "figures" / name).is_file()
