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


def _descendants(root: int) -> set[int]:
    """Every live process started, directly or not, by `root` (Linux /proc)."""
    from pathlib import Path
    parents = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                parents[int(entry.name)] = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                pass
    found, grew = {root}, True
    while grew:
        more = {pid for pid, parent in parents.items() if parent in found} - found
        found |= more
        grew = bool(more)
    return found - {root}


def _alive(pid: int) -> bool:
    from pathlib import Path
    try:
        return (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


@pytest.mark.slow
def test_a_killed_ray_driver_leaves_no_job_result_and_no_ray_process_and_resumes_to_the_same_results(tmp_path):
    """After SIGKILL of the driver of a local Ray study: no job result is written afterwards, no
    process of its Ray session is alive 5 s later, and --resume gives the uninterrupted results."""
    import os
    import signal
    import time
    from pathlib import Path
    pytest.importorskip("ray")
    if not Path("/proc").is_dir():
        pytest.skip("the Ray watchdog reads /proc (Linux)")
    sets = [a for k, v in TINY.items() for a in ("--set", f"{k}={v}")]
    argv = [sys.executable, "-m", "pe_mujoco", "sweep", "--seeds", "2", "--techniques", "qlbgfc,reward_ga", "--modes",
            "kinematic", "--horizon", "10", "--quiet", "--out", str(tmp_path / "ray"), *sets, "--backend", "ray"]
    driver = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline, started = time.time() + 120, False
    while time.time() < deadline and not started:                  # the local Ray is up and its jobs started
        started = (tmp_path / "ray" / "jobs").is_dir() and any((tmp_path / "ray" / "jobs").iterdir())
        time.sleep(0.2)
    assert started, "the Ray study did not start"
    time.sleep(1.0)
    ray_processes = _descendants(driver.pid)                       # its servers, workers and agents
    assert ray_processes
    os.kill(driver.pid, signal.SIGKILL)
    driver.wait()
    results = lambda: sorted((tmp_path / "ray" / "jobs").glob("*/result.json"))   # noqa: E731
    written = results()
    time.sleep(5)
    assert results() == written                                  # nothing finished for a dead driver
    assert [pid for pid in ray_processes if _alive(pid)] == []
    resumed = subprocess.run([*argv, "--resume"], capture_output=True, text=True, timeout=900)
    assert resumed.returncode == 0, resumed.stderr
    local = sweep(tmp_path / "local", "--backend", "local", "--jobs", "1")
    assert local.returncode == 0, local.stderr
    assert without_times(tmp_path / "ray" / "results.json") == without_times(tmp_path / "local" / "results.json")
