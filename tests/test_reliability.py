"""Faults survived and runs reproducible: a real kill and resume, corrupt files, threads."""
import json
import os
import signal
import subprocess
import sys
import time
import zipfile

import numpy as np
import pytest

from pe_mujoco import preset
from pe_mujoco.core.config import with_overrides
from pe_mujoco.core.files import CorruptFileError, read_npz, write_npz
from pe_mujoco.study.runs.checkpoint import Checkpoint
from pe_mujoco.study.studies.reproduce import run

SETTINGS = {"qlambda.episodes": 40, "qlambda.max_plays": 500, "stage1.iterations": 30, "stage1.population": 30, "stage1.plays": 60,
            "stage2.iterations": 60, "stage2.population": 20, "stage2.plays": 300,
            "reward_ga.iterations": 150, "reward_ga.population": 20, "reward_ga.plays": 300, "eval_plays": 600}


def cli_args(out):
    sets = [a for k, v in SETTINGS.items() for a in ("--set", f"{k}={v}")]
    return [sys.executable, "-m", "pe_mujoco", "reproduce", "--scale", "quick", "--seed", "3", "--no-video", "--quiet",
            "--out", str(out), *sets]


def results_without_times(out):
    data = json.loads((out / "results.json").read_text())
    data.pop("learning_time_s")
    return data


def test_a_killed_reproduce_resumes_to_the_same_results(tmp_path):
    complete, killed = tmp_path / "complete", tmp_path / "killed"
    assert subprocess.run(cli_args(complete), capture_output=True, timeout=600).returncode == 0
    process = subprocess.Popen(cli_args(killed), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    checkpoint = killed / "checkpoint" / "stage2.npz"
    deadline = time.time() + 300
    while not checkpoint.exists() and process.poll() is None and time.time() < deadline:
        time.sleep(0.01)
    process.send_signal(signal.SIGKILL)                       # a real signal to a real process, part way
    process.wait()
    assert process.returncode == -signal.SIGKILL
    assert not (killed / "results.json").exists(), "the run finished before the kill; make it longer"
    resumed = subprocess.run(cli_args(killed)[:3] + ["reproduce", "--out", str(killed), "--resume", "--no-video", "--quiet"],
                             capture_output=True, text=True, timeout=600)
    assert resumed.returncode == 0, resumed.stderr
    assert results_without_times(killed) == results_without_times(complete)
    for name in ("qlbgfc_pursuer.json", "reward_ga_evader.json"):
        assert json.loads((killed / "policies" / name).read_text()) == json.loads((complete / "policies" / name).read_text())


def test_resume_refuses_a_checkpoint_from_another_run(tmp_path):
    run(tiny("kinematic"), tmp_path / "a", log=lambda *a: None)
    other = with_overrides(tiny("kinematic"), {"seed": 2})
    run(other, tmp_path / "b", log=lambda *a: None)
    (tmp_path / "a" / "results.json").unlink()
    (tmp_path / "b" / "checkpoint" / "stage2.npz").replace(tmp_path / "a" / "checkpoint" / "stage2.npz")   # seed 2's
    result = subprocess.run([sys.executable, "-m", "pe_mujoco", "reproduce", "--out", str(tmp_path / "a"), "--resume",
                             "--no-video", "--quiet"], capture_output=True, text=True, timeout=300)
    assert result.returncode == 2 and "another configuration" in result.stderr and "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and not (tmp_path / "a" / "results.json").exists()


def test_resume_needs_a_run_to_resume(tmp_path):
    result = subprocess.run([sys.executable, "-m", "pe_mujoco", "reproduce", "--out", str(tmp_path / "none"), "--resume"],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 2 and "nothing to resume" in result.stderr and "Traceback" not in result.stderr


def test_truncated_npz_and_foreign_checkpoints_give_clear_errors(tmp_path):
    write_npz(tmp_path / "a.npz", x=np.arange(1000.0))
    data = (tmp_path / "a.npz").read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(CorruptFileError, match="truncated or corrupt"):
        read_npz(tmp_path / "cut.npz")
    with pytest.raises(CorruptFileError, match="not a pe-mujoco checkpoint"):
        Checkpoint(tmp_path).load("a", np.random.default_rng(0))
    assert zipfile.is_zipfile(tmp_path / "a.npz")


def test_checkpoint_restores_the_random_state(tmp_path):
    rng = np.random.default_rng(5)
    rng.random(17)
    Checkpoint(tmp_path).save("s", rng, {"v": np.ones(3)}, step=4)
    expected = rng.random(5)
    other = np.random.default_rng(99)
    arrays, meta = Checkpoint(tmp_path).load("s", other)
    np.testing.assert_array_equal(other.random(5), expected)
    assert meta == {"step": 4} and arrays["v"].tolist() == [1.0, 1.0, 1.0]


def tiny(mode):
    return with_overrides(preset("quick", seed=1, mode=mode), {
        "qlambda.episodes": 5, "qlambda.max_plays": 150, "stage1.iterations": 4, "stage1.population": 8, "stage1.plays": 60,
        "stage2.iterations": 3, "stage2.population": 6, "stage2.plays": 60, "reward_ga.iterations": 3,
        "reward_ga.population": 6, "reward_ga.plays": 60, "eval_plays": 150})


@pytest.mark.parametrize("mode", ["kinematic", "physics"])
def test_same_seed_same_results_on_any_number_of_threads(tmp_path, mode):
    import numba
    outcomes = []
    for threads in (1, 2):
        numba.set_num_threads(threads)
        try:
            run(with_overrides(tiny(mode), {"physics.threads": threads}), tmp_path / f"t{threads}", log=lambda *a: None)
        finally:
            numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)
        outcomes.append(results_without_times(tmp_path / f"t{threads}"))
    assert outcomes[0] == outcomes[1]


def test_checkpoints_are_written_during_a_run_and_every_file_honours_the_umask(tmp_path):
    previous = os.umask(0o027)
    try:
        run(tiny("kinematic"), tmp_path, log=lambda *a: None)
    finally:
        os.umask(previous)
    names = sorted(p.name for p in (tmp_path / "checkpoint").glob("*.npz"))
    assert names == ["phase1.npz", "reward_ga.npz", "stage1.npz", "stage2.npz"]
    assert not any(name.endswith(".tmp") for name in os.listdir(tmp_path))
    files = [p for p in tmp_path.rglob("*") if p.is_file()]
    kinds = {p.parent.name if p.parent != tmp_path else p.suffix for p in files}
    assert {"checkpoint", "figures", "policies", "history", ".json", ".md"} <= kinds
    modes = {str(p.relative_to(tmp_path)): oct(p.stat().st_mode & 0o777) for p in files}
    assert set(modes.values()) == {oct(0o640)}, modes                  # 0o666 & ~0o027, checkpoints and figures too


def test_every_checkpoint_carries_the_fingerprint_of_its_configuration(tmp_path):
    from pe_mujoco.study.pipeline import driver
    config = tiny("kinematic")
    run(config, tmp_path, log=lambda *a: None)
    for stage, trainer in (("phase1", "qlbgfc"), ("stage1", "qlbgfc"), ("stage2", "qlbgfc"), ("reward_ga", "reward_ga")):
        meta = json.loads(str(np.load(tmp_path / "checkpoint" / f"{stage}.npz")["__meta__"]))
        assert meta["fingerprint"] == driver.stage_fingerprint(config, stage, trainer)
        other = with_overrides(config, {"stage2.population": 8, "reward_ga.population": 8, "qlambda.episodes": 6,
                                        "stage1.population": 10, "stage1.plays": 60})
        assert meta["fingerprint"] != driver.stage_fingerprint(other, stage, trainer)


def test_resume_refuses_a_checkpoint_of_another_population_size(tmp_path):
    run(tiny("kinematic"), tmp_path / "a", log=lambda *a: None)
    run(with_overrides(tiny("kinematic"), {"stage2.population": 8}), tmp_path / "b", log=lambda *a: None)
    (tmp_path / "a" / "results.json").unlink()
    (tmp_path / "b" / "checkpoint" / "stage2.npz").replace(tmp_path / "a" / "checkpoint" / "stage2.npz")
    result = subprocess.run([sys.executable, "-m", "pe_mujoco", "reproduce", "--out", str(tmp_path / "a"), "--resume",
                             "--no-video", "--quiet"], capture_output=True, text=True, timeout=300)
    assert result.returncode == 2 and "another configuration" in result.stderr and "stage2.npz" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and not (tmp_path / "a" / "results.json").exists()


def test_two_runs_into_one_folder_cannot_mix(tmp_path):
    """The second run moves the first one's outputs aside: no file of seed 1 is left beside seed 2's config."""
    run(tiny("kinematic"), tmp_path, log=lambda *a: None)
    run(with_overrides(tiny("kinematic"), {"seed": 2}), tmp_path, log=lambda *a: None)
    assert json.loads((tmp_path / "results.json").read_text())["seed"] == 2
    for name in ("qlbgfc_pursuer.json", "reward_ga_evader.json"):
        assert json.loads((tmp_path / "policies" / name).read_text()) != \
            json.loads(next(tmp_path.glob(f"previous-*/policies/{name}")).read_text())
    (previous,) = tmp_path.glob("previous-*")
    assert json.loads((previous / "results.json").read_text())["seed"] == 1
    assert json.loads((previous / "config.json").read_text())["seed"] == 1
