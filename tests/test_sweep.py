"""Sweeps: `sweep` is `compare` by another name; the same jobs on the local pool and on a local Ray
give identical results."""
import json
import subprocess
import sys

import pytest

TINY = {"qlambda.episodes": 5, "qlambda.max_plays": 150, "stage1.iterations": 3, "stage1.population": 6, "stage1.plays": 60,
        "stage2.iterations": 2, "stage2.population": 4, "stage2.plays": 60, "reward_ga.iterations": 2,
        "reward_ga.population": 4, "reward_ga.plays": 60}


def sweep(out, *extra, command="sweep"):
    sets = [a for k, v in TINY.items() for a in ("--set", f"{k}={v}")]
    return subprocess.run([sys.executable, "-m", "pe_mujoco", command, "--seeds", "2", "--techniques", "qlbgfc,reward_ga",
                           "--modes", "kinematic", "--horizon", "10", "--quiet", "--out", str(out), *sets, *extra],
                          capture_output=True, text=True, timeout=900)


def without_times(path):
    data = json.loads(path.read_text())
    data.pop("learning_time_s")
    return data


def test_local_sweep_is_compare_with_the_same_flags(tmp_path):
    result = sweep(tmp_path / "local", "--backend", "local", "--jobs", "2")
    assert result.returncode == 0, result.stderr
    data = json.loads((tmp_path / "local" / "results.json").read_text())
    assert data["techniques"] == ["classical", "reward_ga", "qlbgfc"] and data["modes"] == ["kinematic"]
    assert set(data["summary"]["kinematic"]) == {"classical", "reward_ga@kinematic", "qlbgfc@kinematic"}
    assert data["summary"]["kinematic"]["qlbgfc@kinematic"]["games"] == 2 * 25
    assert "qlbgfc_vs_classical" in data["cross_play"]["kinematic"] and data["divergence"] == {}
    assert (tmp_path / "local" / "report.md").is_file()
    same = sweep(tmp_path / "compare", "--jobs", "1", command="compare")
    assert same.returncode == 0, same.stderr
    assert without_times(tmp_path / "compare" / "results.json") == without_times(tmp_path / "local" / "results.json")


def test_ray_and_local_backends_give_identical_results(tmp_path):
    pytest.importorskip("ray")
    local = sweep(tmp_path / "local", "--backend", "local", "--jobs", "1")
    assert local.returncode == 0, local.stderr
    ray_run = sweep(tmp_path / "ray", "--backend", "ray")
    assert ray_run.returncode == 0, ray_run.stderr
    assert without_times(tmp_path / "ray" / "results.json") == without_times(tmp_path / "local" / "results.json")


def test_bad_sweep_options_are_one_line_errors(tmp_path):
    for extra, message in ((["--techniques", "magic"], "--techniques must be"), (["--backend", "slurm"], "backend must be"),
                           (["--modes", "ideal"], "--modes must be"), (["--address", "x:1"], "--address goes with")):
        result = sweep(tmp_path / "bad", *extra)
        assert result.returncode == 2 and message in result.stderr and "Traceback" not in result.stderr


def test_sweep_dry_run_is_compare_dry_run_and_writes_nothing(tmp_path):
    result = sweep(tmp_path / "never", "--dry-run")
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("sweep --dry-run (2 seeds, quick, qlbgfc, reward_ga in kinematic): estimated ")
    assert "6 jobs (4 training, 2 evaluation)" in result.stdout and "nothing was run or written" in result.stdout
    assert not (tmp_path / "never").exists()
