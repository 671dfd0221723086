"""The command line under misuse: every user error and every OS error a user can fix is exactly
one line on stderr and exit status 2, found before any work; one run owns its --out (a lock,
fingerprints to resume by, earlier outputs moved aside); pool workers die with their parent."""
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from pe_mujoco import cli
from pe_mujoco.control.fuzzy import N_PARAMS
from pe_mujoco.control.policy_files import PolicyFileError, save_controller, save_lookup_table
from pe_mujoco.core.config import EVADER, PURSUER, GameConfig, QLambdaConfig, preset, with_overrides
from pe_mujoco.core.errors import ConfigError, RunFailed
from pe_mujoco.study.pipeline import driver
from pe_mujoco.study.runs import jobs as job_runner
from pe_mujoco.study.runs import outdir
from pe_mujoco.study.studies import compare
from pe_mujoco.study.studies import play as play_module

TINY = {"qlambda.episodes": 5, "qlambda.max_plays": 150, "stage1.iterations": 3, "stage1.population": 6, "stage1.plays": 60,
        "stage2.iterations": 2, "stage2.population": 4, "stage2.plays": 60, "reward_ga.iterations": 2,
        "reward_ga.population": 4, "reward_ga.plays": 60, "eval_plays": 150}


def sets(overrides):
    return [a for k, v in overrides.items() for a in ("--set", f"{k}={v}")]


def no_work(*_args, **_kwargs):
    raise AssertionError("work started before the arguments were validated")


@pytest.fixture
def guarded(monkeypatch):
    """Training, study jobs and games fail the test if they start."""
    monkeypatch.setattr(driver, "train_all", no_work)
    monkeypatch.setattr(driver, "train", no_work)
    monkeypatch.setattr(job_runner, "run_jobs", no_work)
    monkeypatch.setattr(play_module, "evaluate_pair", no_work)


def policy_files(folder: Path) -> dict:
    """Malformed policy files, each next to a good one of the same kind."""
    game, files = GameConfig(), {}
    params = np.concatenate([np.zeros(6), np.full(6, 0.5), np.zeros(9)])
    save_controller(folder / "good.json", PURSUER, params, game, "qlbgfc")
    good = json.loads((folder / "good.json").read_text())
    variants = {
        "game_string": {**good, "game": "fast"},
        "sigma_zero": {**good, "params": [*params[:6], *np.zeros(6), *params[12:]]},
        "params_text": {**good, "params": ["a"] * N_PARAMS},
        "params_short": {**good, "params": params[:5].tolist()},
        "no_kind": {k: v for k, v in good.items() if k != "kind"},
        "a_list": [1, 2, 3],
    }
    save_lookup_table(folder / "table.json", EVADER, np.zeros(121), np.zeros((121, 21)), game, QLambdaConfig())
    table = json.loads((folder / "table.json").read_text())
    variants["table_length"] = {**table, "greedy_steering": [0.0] * 7}
    variants["table_qlambda_string"] = {**table, "qlambda": "fine"}
    variants["table_qlambda_extra"] = {**table, "qlambda": {**table["qlambda"], "bogus": 1}}
    variants["table_nan"] = {**table, "greedy_steering": [float("nan")] * 121}
    for name, data in variants.items():
        (folder / f"{name}.json").write_text(json.dumps(data))
        files[name] = str(folder / f"{name}.json")
    return files


def saved_run(folder: Path, data) -> str:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "config.json").write_text(json.dumps(data))
    return str(folder)


def probes(tmp: Path):
    """(argv, message expected in the error line) for each misuse."""
    (tmp / "a_file").write_text("x")
    (tmp / "folder.mp4").mkdir()
    good_config = preset("quick", seed=3).to_dict()
    p = policy_files(tmp)
    out = str(tmp / "out")
    reproduced = saved_run(tmp / "reproduced", good_config)                 # a finished reproduce run's folder
    (tmp / "reproduced" / "results.json").write_text("{}")
    (tmp / "reproduced" / "policies").mkdir()
    (tmp / "compared").mkdir()
    (tmp / "compared" / "study.json").write_text("{}")
    compared = str(tmp / "compared")
    (tmp / "empty").mkdir()
    dangling, looped = str(tmp / "dangling"), str(tmp / "loop")
    os.symlink(tmp / "nowhere", dangling)
    os.symlink(looped, looped)
    os.symlink(tmp / "nowhere.mp4", dangling + ".mp4")
    fifo = str(tmp / "fifo.json")
    os.mkfifo(fifo)
    return [
        (["reproduce", "--out", str(tmp / "a_file"), "--no-video"], "is a file, not a folder"),
        (["reproduce", "--out", str(tmp / "a_file" / "sub"), "--no-video"], "is a file, not a folder"),
        (["reproduce", "--out", out, "--fps", "inf"], "--fps must be a finite number in (0, 240]"),
        (["reproduce", "--out", out, "--fps", "1e9"], "--fps must be"),
        (["reproduce", "--out", out, "--fps", "0"], "--fps must be"),
        (["reproduce", "--out", out, "--width", "5"], "--width must be an integer in [16, 7680]"),
        (["reproduce", "--out", out, "--height", "100000"], "--height must be"),
        (["reproduce", "--out", out, "--video-seconds", "nan"], "--video-seconds must be"),
        (["reproduce", "--out", out, "--camera", "nowhere"], "--camera must be"),
        (["reproduce", "--out", out, "--quality", "ultra"], "--quality must be one of"),
        (["reproduce", "--out", out, "--set", "game.train_start_distance=5"], "game.train_start_distance must be a list of 2"),
        (["reproduce", "--out", out, "--set", "qlambda.state_step=1e-4"], "beyond the 4,000,000 entries allowed"),
        (["reproduce", "--out", out, "--set", "qlambda.state_step=5"], "single state per input"),
        (["reproduce", "--out", out, "--set", "qlambda.action_step=5"], "leaves the pursuer a single action"),
        (["reproduce", "--out", out, "--set", "qlambda.episodes=1e400"], "qlambda.episodes must be an integer"),
        (["reproduce", "--out", out, "--set", "eval_plays=100000000"], "eval_plays must be an integer in [1, 1000000]"),
        (["reproduce", "--out", out, "--set", "game=5"], "is a section"),
        (["reproduce", "--out", out, "--set", "physics.collide_cars=1"], "true or false"),
        (["reproduce", "--out", out, "--set", "game.pursuer_speed=fast"], "must be a number"),
        (["reproduce", "--resume", "--no-video", "--out", saved_run(tmp / "extra", {**good_config, "extra": 1})],
         "unknown key 'extra'"),
        (["reproduce", "--resume", "--no-video", "--out", saved_run(tmp / "gamestr", {**good_config, "game": "x"})],
         "game must be an object"),
        (["reproduce", "--resume", "--no-video", "--out",
          saved_run(tmp / "badfield", {**good_config, "qlambda": {**good_config["qlambda"], "episodes": "many"}})],
         "qlambda.episodes must be an integer"),
        (["reproduce", "--resume", "--no-video", "--out", saved_run(tmp / "list", [1, 2])], "must hold a JSON object"),
        (["reproduce", "--resume", "--no-video", "--out", saved_run(tmp / "str", "x")], "must hold a JSON object"),
        (["reproduce", "--resume", "--no-video", "--out", str(tmp / "none")], "nothing to resume"),
        (["reproduce", "--resume", "--no-video", "--seed", "4", "--out", saved_run(tmp / "seed3", good_config)],
         "--seed 4 (the run has 3)"),
        (["reproduce", "--resume", "--no-video", "--set", "stage2.population=8", "--out", saved_run(tmp / "pop", good_config)],
         "--set stage2.population=8 (the run has 30)"),
        (["reproduce", "--resume", "--no-video", "--scale", "paper", "--out", saved_run(tmp / "scale", good_config)],
         "--scale paper (the run has quick)"),
        (["compare", "--out", out, "--seed", "3"], "has no --seed"),
        (["compare", "--out", out, "--mode", "physics"], "has no --mode"),
        (["regimes", "--out", out, "--mode", "physics"], "plays every grid point in both modes"),
        (["sweep", "--out", out, "--seed", "1"], "has no --seed"),
        (["compare", "--out", out, "--seeds", "100000000"], "--seeds must be an integer in [1, 1000]"),
        (["compare", "--out", out, "--jobs", "0"], "--jobs must be an integer in [1, "),
        (["compare", "--out", out, "--jobs", "100000"], "--jobs must be an integer in [1, "),
        (["compare", "--out", out, "--horizon", "inf"], "--horizon must be"),
        (["compare", "--out", out, "--horizon", "0.01"], "at least one control period"),
        (["compare", "--out", str(tmp / "a_file")], "is a file, not a folder"),
        (["compare", "--out", out, "--set", "qlambda.state_step=1e-4"], "entries allowed"),
        (["play", "--max-plays", "10000000"], "--max-plays must be an integer in [1, 1000000]"),
        (["play", "--max-plays", "0"], "--max-plays must be"),
        (["play", "--start", "nan", "0"], "--start must be a finite number"),
        (["play", "--start", "1e300", "0"], "--start must be"),
        (["play", "--out", str(tmp / "a_file")], "is a file, not a folder"),
        (["play", "--video", str(tmp / "folder.mp4")], "is a folder, not a file"),
        (["play", "--video", str(tmp / "x.avi")], "must end in .mp4 or .gif"),
        (["play", "--video", str(tmp / "v.mp4"), "--fps", "inf"], "--fps must be"),
        (["play", "--pursuer", p["game_string"]], '"game" must be an object'),
        (["play", "--pursuer", p["sigma_zero"]], "sigma, params[6:12]) must be > 0"),
        (["play", "--pursuer", p["params_text"]], "'params' must be a list of numbers"),
        (["play", "--pursuer", p["params_short"]], "params must be 21 finite numbers"),
        (["play", "--pursuer", p["no_kind"]], "unknown policy kind None"),
        (["play", "--pursuer", p["a_list"]], "not a pe-mujoco policy file"),
        (["play", "--evader", p["table_length"]], "one entry per state (121)"),
        (["play", "--evader", p["table_qlambda_string"]], '"qlambda" must be an object'),
        (["play", "--evader", p["table_qlambda_extra"]], "unknown qlambda parameter(s) ['bogus']"),
        (["play", "--evader", p["table_nan"]], "must hold finite numbers"),
        # issue 26: every subcommand through the same door; --resume of another subcommand's folder, or of nothing
        (["compare", "--resume", "--out", reproduced], "holds the outputs of `pe-mujoco reproduce`, not of `pe-mujoco compare`"),
        (["sweep", "--resume", "--out", reproduced], "holds the outputs of `pe-mujoco reproduce`"),
        (["compare", "--resume", "--out", str(tmp / "empty")], "nothing to resume"),
        (["reproduce", "--resume", "--no-video", "--out", compared], "holds the outputs of `pe-mujoco compare`"),
        (["reproduce", "--resume", "--no-video", "--seeds", "2", "--out", reproduced],
         "holds the outputs of `pe-mujoco reproduce`, not of `pe-mujoco reproduce --seeds`"),
        (["regimes", "--resume", "--policies", "none", "--out", reproduced], "holds the outputs of `pe-mujoco reproduce`"),
        (["regimes", "--resume", "--policies", "none", "--out", str(tmp / "empty")], "nothing to resume"),
        # validation before the folder is touched, naming the user's option
        (["reproduce", "--out", out, "--mode", "physics", "--set", "physics.timestep=0.03"], "physics.timestep must divide"),
        (["compare", "--out", out, "--set", "physics.timestep=0.03"], "physics.timestep must divide"),
        (["reproduce", "--out", out, "--set", "physics.solver_iterations=99999999999"],
         "physics.solver_iterations must be an integer in [1, 100000]"),
        (["regimes", "--out", out, "--policies", "none", "--set", "physics.solver_iterations=99999999999"],
         "physics.solver_iterations must be"),
        (["reproduce", "--out", out, "--set", "stage2.population=100000000000"], "stage2.population must be an integer in [2, "),
        (["compare", "--out", out, "--set", "reward_ga.population=100000000000"], "reward_ga.population must be"),
        (["regimes", "--out", out, "--set", "stage2.population=100000000000"], "stage2.population must be"),
        (["regimes", "--out", out, "--policies", "none", "--starts", "100000000"], "--starts must be an integer in [1, 100000]"),
        (["regimes", "--out", out, "--policies", "none", "--starts", "0"], "--starts must be an integer in [1, "),
        (["regimes", "--out", out, "--policies", "none", "--horizon", "0"], "--horizon must be a finite number in (0, "),
        (["regimes", "--out", out, "--policies", "none", "--jobs", "1000"], "--jobs must be an integer in [1, "),
        (["regimes", "--out", out, "--policies", reproduced + "/policies", "--out", reproduced],
         "is inside --out"),
        (["reproduce", "--out", out, "--set", "game.eval_evader_start=[1e154, 0]"],
         "game.eval_evader_start must be a finite number in [-1e+06, 1e+06]"),
        # --set refuses the top-level fields, pointing at their own options
        (["reproduce", "--out", out, "--set", "scale=paper"], "--set scale=... is refused: scale has its own option, --scale"),
        (["reproduce", "--out", out, "--seeds", "2", "--set", "seed=5"], "--set seed=... is refused"),
        (["compare", "--out", out, "--set", "seed=3"], "--set seed=... is refused"),
        (["reproduce", "--out", out, "--set", "mode=physics"], "--set mode=... is refused: mode has its own option, --mode"),
        (["regimes", "--out", out, "--policies", "none", "--set", "seed=3"], "--set seed=... is refused"),
        # one line, the right one
        (["reproduce", "--out", "", "--no-video"], "--out is empty"),
        (["play", "--out", ""], "--out is empty"),
        (["bench", "--out", str(tmp / "bench.txt")], "bench writes no files (it prints its table): drop --out"),
        (["reproduce", "--out", dangling, "--no-video"], "is a symbolic link to nothing"),
        (["play", "--out", looped], "is a symbolic link to nothing"),
        (["play", "--video", dangling + ".mp4"], "is a symbolic link to nothing"),
        (["play", "--pursuer", str(tmp / "empty")], "is a folder, not a policy file"),
        (["play", "--pursuer", fifo], "is not a regular file"),
    ]


def test_every_misuse_is_one_line_and_status_2_before_any_work(tmp_path, capsys, guarded):
    table = probes(tmp_path)
    assert len(table) > 50
    failures = []
    for argv, message in table:
        capsys.readouterr()
        status = cli.main(argv)
        err = capsys.readouterr().err
        lines = err.strip().splitlines()
        if not (status == 2 and len(lines) == 1 and message in lines[0] and "Traceback" not in err
                and lines[0].startswith(f"pe-mujoco {argv[0]}: error: ")):
            failures.append(f"{argv}: status {status}, stderr {err!r} (expected {message!r})")
    assert not failures, "\n".join(failures)
    assert not (tmp_path / "out").exists()                       # nothing was created for a refused run


@pytest.mark.parametrize("error, message", [
    (OSError(28, "No space left on device", "/full/results.json"), "No space left on device: /full/results.json (the disk is full"),
    (PermissionError(13, "Permission denied", "/root/x"), "Permission denied: /root/x"),
    (IsADirectoryError(21, "Is a directory", "/tmp"), "Is a directory: /tmp"),
    (FileExistsError(17, "File exists", "/tmp/x"), "File exists: /tmp/x"),
    (MemoryError("Unable to allocate 33.0 GiB"), "out of memory (Unable to allocate 33.0 GiB)"),
    (ConfigError("first line\nsecond line"), "first line second line"),
    (PolicyFileError("policy.npz: field 'kind' is missing"), "policy.npz: field 'kind' is missing"),
    (RunFailed("the first run failed (status 1)"), "the first run failed (status 1)"),
])
def test_main_turns_each_error_type_into_one_line(monkeypatch, capsys, error, message):
    def fails(*_args, **_kwargs):
        raise error
    monkeypatch.setattr(play_module, "play", fails)
    monkeypatch.delenv("PE_MUJOCO_DEBUG", raising=False)
    assert cli.main(["play"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err and "Traceback" not in err


@pytest.mark.parametrize("bug", [TypeError("'NoneType' object is not subscriptable"), KeyError("game"),
                                 AttributeError("'str' object has no attribute 'items'"), ZeroDivisionError("division"),
                                 OverflowError("cannot convert float infinity to integer"), ValueError("a bug"),
                                 RuntimeError("a bug")])
def test_a_bug_in_the_code_keeps_its_traceback(monkeypatch, bug):
    """Only the project's own errors (core.errors.UserError), OSError and MemoryError are a user's
    to act on; anything else is a bug and is not dressed up as "malformed input"."""
    def fails(*_args, **_kwargs):
        raise bug
    monkeypatch.setattr(play_module, "play", fails)
    monkeypatch.delenv("PE_MUJOCO_DEBUG", raising=False)
    with pytest.raises(type(bug)):
        cli.main(["play"])


def test_debug_shows_the_traceback(monkeypatch):
    monkeypatch.setattr(play_module, "play", lambda *a, **k: {}["missing"])
    monkeypatch.setenv("PE_MUJOCO_DEBUG", "1")
    with pytest.raises(KeyError):
        cli.main(["play"])


def run_cli(*args, timeout=300, prefix=(), **kwargs):
    return subprocess.run([*prefix, sys.executable, "-m", "pe_mujoco", *args], capture_output=True, text=True,
                          timeout=timeout, **kwargs)


def assert_one_line_error(result, message):
    assert result.returncode == 2, (result.returncode, result.stdout, result.stderr)
    assert "Traceback" not in result.stderr and len(result.stderr.strip().splitlines()) == 1, result.stderr
    assert message in result.stderr, result.stderr


def test_real_processes_fail_in_one_line_before_training(tmp_path):
    started = time.perf_counter()
    assert_one_line_error(run_cli("reproduce", "--out", str(tmp_path / "r"), "--fps", "inf"), "--fps must be")
    assert_one_line_error(run_cli("reproduce", "--out", str(tmp_path / "r"), "--width", "5"), "--width must be")
    assert_one_line_error(run_cli("reproduce", "--out", str(tmp_path / "r"), "--set", "qlambda.state_step=1e-4"),
                          "entries allowed")
    assert time.perf_counter() - started < 120                # refused up front, not after training
    assert not (tmp_path / "r").exists()


# --- an unwritable folder, a full disk ------------------------------------------------------------
def _setpriv_prefix(tmp_path) -> list[str]:
    """A command prefix that drops CAP_DAC_OVERRIDE (root ignores permissions otherwise); skips
    when there is none that works here."""
    if shutil.which("setpriv") is None:
        pytest.skip("setpriv is not available")
    locked = tmp_path / "locked"
    locked.mkdir(exist_ok=True)
    locked.chmod(0o555)
    for prefix in (["setpriv", "--inh-caps=-dac_override", "--bounding-set=-dac_override"],
                   ["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups"]):
        probe = subprocess.run([*prefix, "sh", "-c", f"touch {locked}/probe"], capture_output=True)
        if probe.returncode != 0 and not (locked / "probe").exists():
            return prefix
        (locked / "probe").unlink(missing_ok=True)
    pytest.skip("cannot drop the permission to write everywhere here")


def test_an_unwritable_folder_is_one_line(tmp_path):
    prefix = _setpriv_prefix(tmp_path)
    tmp_path.chmod(0o755)
    locked = tmp_path / "locked"
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba"), "MPLCONFIGDIR": str(tmp_path / "mpl")}
    (tmp_path / "numba").mkdir()
    (tmp_path / "mpl").mkdir()
    for path in (tmp_path / "numba", tmp_path / "mpl"):
        path.chmod(0o777)
    cases = [(["play", "--max-plays", "20", "--out", str(locked)], "not writable"),
             (["play", "--max-plays", "20", "--out", str(locked / "new")], "not writable"),
             (["reproduce", "--no-video", "--out", str(locked / "run")], "not writable"),
             (["compare", "--out", str(locked)], "not writable")]
    for argv, message in cases:
        assert_one_line_error(run_cli(*argv, prefix=prefix, env=env, cwd=tmp_path), message)
    assert os.listdir(locked) == []


@pytest.fixture
def full_disk(tmp_path):
    """A 64 KiB tmpfs, filled up; skipped where it cannot be mounted."""
    mount = tmp_path / "tiny"
    mount.mkdir()
    result = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(mount)], capture_output=True)
    if result.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {result.stderr.decode().strip()}")
    try:
        (mount / "out").mkdir()
        handle = os.open(mount / "filler", os.O_WRONLY | os.O_CREAT)
        try:
            while os.write(handle, b"\0" * 512):
                pass
        except OSError:
            pass
        finally:
            os.close(handle)
        yield mount
    finally:
        subprocess.run(["umount", str(mount)], capture_output=True)


def test_a_full_disk_is_one_line_and_leaves_no_partial_file(full_disk):
    out = full_disk / "out"
    result = run_cli("play", "--max-plays", "50", "--out", str(out))
    assert_one_line_error(result, "No space left on device")
    assert "disk is full" in result.stderr
    assert not (out / "play.json").exists() and not [p for p in out.iterdir() if p.name.endswith(".tmp")]
    video = run_cli("play", "--max-plays", "600", "--video", str(full_disk / "game.mp4"), "--quiet")
    if "RenderingUnavailable" not in video.stderr and "OpenGL" not in video.stderr:
        assert_one_line_error(video, "No space left on device")              # not ffmpeg's broken pipe, 11 lines
        assert not [p for p in full_disk.iterdir() if "game" in p.name]      # neither the video nor .game.partial.mp4


# --- one run owns its --out --------------------------------------------------------------------------
def test_a_second_run_into_a_busy_folder_is_refused(tmp_path, capsys):
    with outdir.owned(tmp_path, "reproduce"):
        assert cli.main(["play", "--max-plays", "20", "--out", str(tmp_path)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "is in use by another run" in err and f"pid {os.getpid()}" in err
        assert not (tmp_path / "play.json").exists()
    assert cli.main(["play", "--max-plays", "20", "--out", str(tmp_path)]) == 0     # free again afterwards
    assert (tmp_path / "play.json").is_file() and not (tmp_path / outdir.LOCK_NAME).exists()


def test_a_busy_folder_is_refused_across_processes(tmp_path):
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from pe_mujoco.study.runs import outdir\n"
                               f"with outdir.owned({str(tmp_path)!r}, 'compare'):\n print('held', flush=True); time.sleep(60)"],
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        assert_one_line_error(run_cli("play", "--max-plays", "20", "--out", str(tmp_path)), f"pid {holder.pid}")
    finally:
        holder.kill()
        holder.wait()
    result = run_cli("play", "--max-plays", "20", "--out", str(tmp_path))      # the holder was SIGKILLed: stale
    assert result.returncode == 0, result.stderr
    assert "taking over the lock" in result.stderr and f"pid {holder.pid}" in result.stderr


def test_a_stale_lock_of_a_dead_pid_is_taken_over_with_a_message(tmp_path, capsys):
    dead = subprocess.Popen(["true"])
    dead.wait()
    (tmp_path / outdir.LOCK_NAME).write_text(json.dumps({"pid": dead.pid, "host": "here", "command": "reproduce",
                                                         "started": 0}))
    assert cli.main(["play", "--max-plays", "20", "--out", str(tmp_path)]) == 0
    err = capsys.readouterr().err
    assert "taking over the lock" in err and f"pid {dead.pid}" in err
    assert not (tmp_path / outdir.LOCK_NAME).exists()


def tiny(seed=1):
    return with_overrides(preset("quick", seed=seed), TINY)


def test_a_rerun_moves_the_earlier_outputs_aside_and_an_interrupted_one_mixes_nothing(tmp_path, monkeypatch):
    from pe_mujoco.study.studies.reproduce import run
    run(tiny(1), tmp_path, log=lambda *a: None)
    (tmp_path / "notes.txt").write_text("mine")
    first = json.loads((tmp_path / "results.json").read_text())

    def interrupted(*_args, **_kwargs):
        raise KeyboardInterrupt
    monkeypatch.setattr(driver, "train_all", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run(tiny(2), tmp_path, log=lambda *a: None)
    assert json.loads((tmp_path / "config.json").read_text())["seed"] == 2
    assert not (tmp_path / "results.json").exists() and not (tmp_path / "policies").exists()
    assert not (tmp_path / "checkpoint").exists()
    previous = [p for p in tmp_path.iterdir() if p.name.startswith("previous-")]
    assert len(previous) == 1
    assert json.loads((previous[0] / "results.json").read_text()) == first
    assert json.loads((previous[0] / "config.json").read_text())["seed"] == 1
    assert (previous[0] / "policies" / "qlbgfc_pursuer.json").is_file()
    assert (tmp_path / "notes.txt").read_text() == "mine"              # not one of reproduce's outputs: left alone


def test_resume_refuses_a_config_that_differs_from_the_saved_one(tmp_path):
    from pe_mujoco.study.studies.reproduce import run
    (tmp_path / "config.json").write_text(json.dumps(tiny(1).to_dict()))
    with pytest.raises(outdir.ResumeMismatch, match=r"differs in seed, stage2\.population"):
        run(with_overrides(tiny(1), {"seed": 5, "stage2.population": 8}), tmp_path, resume=True, log=lambda *a: None)


# --- compare ------------------------------------------------------------------------------------------
def study_cli(out, *extra):
    return run_cli("compare", "--out", str(out), "--seeds", "1", "--techniques", "qlambda", "--modes", "kinematic",
                   "--horizon", "5", "--jobs", "1", "--quiet", *sets({k: v for k, v in TINY.items() if k != "eval_plays"}),
                   *extra, timeout=600)


def test_compare_resume_refuses_other_settings_and_foreign_jobs(tmp_path):
    out = tmp_path / "study"
    first = study_cli(out)
    assert first.returncode == 0, first.stderr
    results = sorted(out.glob("jobs/*/result.json"))
    assert len(results) == 2
    stamps = [p.stat().st_mtime_ns for p in results]
    assert all(json.loads(p.read_text())["fingerprint"] for p in results)
    assert_one_line_error(study_cli(out, "--resume", "--horizon", "7"), "--horizon 7.0 (the study has 5.0)")
    assert_one_line_error(study_cli(out, "--resume", "--seeds", "2"), "--seeds 2 (the study has 1)")
    assert_one_line_error(study_cli(out, "--resume", "--set", "stage1.population=10"), "--set")
    assert_one_line_error(study_cli(out, "--resume", "--jobs", "0"), "--jobs must be")
    assert [p.stat().st_mtime_ns for p in results] == stamps                 # nothing rerun, nothing removed
    again = study_cli(out, "--resume")                                       # the same settings resume (nothing to do)
    assert again.returncode == 0, again.stderr
    assert [p.stat().st_mtime_ns for p in results] == stamps
    # a job copied in from another study (its fingerprint differs) is refused, even with the same study.json
    job = out / "jobs" / "train_qlambda_kinematic_s0" / "result.json"
    data = json.loads(job.read_text())
    job.write_text(json.dumps({**data, "fingerprint": "0123456789abcdef"}))
    assert_one_line_error(study_cli(out, "--resume"), "train_qlambda_kinematic_s0")
    # without --resume the earlier study is moved aside, whole
    fresh = study_cli(out)
    assert fresh.returncode == 0, fresh.stderr
    previous = [p for p in out.iterdir() if p.name.startswith("previous-")]
    assert len(previous) == 1 and (previous[0] / "jobs" / "train_qlambda_kinematic_s0" / "result.json").is_file()
    assert (previous[0] / "study.json").is_file() and (out / "study.json").is_file()
    assert json.loads((out / "jobs" / "train_qlambda_kinematic_s0" / "result.json").read_text())["fingerprint"] \
        == data["fingerprint"]


def test_the_job_fingerprint_ignores_threads_but_not_the_horizon():
    train, evaluate = compare.study_jobs(Path("/a"), 1, "quick", 100, TINY, threads=1, modes=("kinematic",))
    train2, evaluate2 = compare.study_jobs(Path("/b"), 1, "quick", 100, TINY, threads=4, modes=("kinematic",))
    _, longer = compare.study_jobs(Path("/a"), 1, "quick", 150, TINY, threads=1, modes=("kinematic",))
    assert [j.fingerprint for j in train] == [j.fingerprint for j in train2]
    assert [j.fingerprint for j in evaluate] == [j.fingerprint for j in evaluate2]
    assert evaluate[0].fingerprint != longer[0].fingerprint


# --- pool workers die with their parent -------------------------------------------------------------
def children(pid: int) -> list[int]:
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                found.append(int(entry.name))
    return found


def running(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")


def test_killing_compare_kills_its_pool_workers(tmp_path):
    longer = {**TINY, "qlambda.episodes": 50000, "qlambda.max_plays": 1000, "reward_ga.iterations": 5000,
              "reward_ga.population": 30, "reward_ga.plays": 600}
    process = subprocess.Popen([sys.executable, "-m", "pe_mujoco", "compare", "--out", str(tmp_path), "--seeds", "1",
                                "--techniques", "qlbgfc,reward_ga", "--modes", "kinematic", "--horizon", "5",
                                "--jobs", "2", "--quiet", *sets({k: v for k, v in longer.items() if k != "eval_plays"})],
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline, workers = time.time() + 120, []
        while time.time() < deadline and process.poll() is None:
            workers = [p for p in children(process.pid)
                       if b"spawn_main" in Path(f"/proc/{p}/cmdline").read_bytes()] if running(process.pid) else []
            if len(workers) >= 2 and (tmp_path / "jobs").is_dir():
                break
            time.sleep(0.1)
        assert len(workers) >= 2, "the pool never started two workers"
        time.sleep(2.0)                                            # the workers are training now
        assert process.poll() is None, "the study ended before the kill; make it longer"
    finally:
        process.send_signal(signal.SIGKILL)
        process.wait()
    deadline = time.time() + 5
    while any(running(p) for p in workers) and time.time() < deadline:
        time.sleep(0.1)
    alive = [p for p in workers if running(p)]
    for pid in alive:
        os.kill(pid, signal.SIGKILL)
    assert not alive, f"pool workers {alive} outlived their SIGKILLed parent"
    results = list(tmp_path.glob("jobs/*/result.json"))
    assert len(results) < 2                                       # killed part way: at most one job recorded
    for path in results:
        json.loads(path.read_text())                              # and whatever was recorded is whole


# --- issue 26: one door into every output folder ------------------------------------------------------
EARLIER = {   # what each subcommand leaves in a finished folder (the files that tell it apart, and its results)
    "reproduce": {"config.json": "{}", "results.json": '{"mode": "kinematic"}', "report.md": "reproduce", "policies/p.json": "{}"},
    "reproduce --seeds": {"seeds.json": "{}", "summary.md": "seeds", "seed_0/results.json": "{}"},
    "compare": {"study.json": "{}", "results.json": "{}", "report.md": "compare", "jobs/train_x/result.json": "{}"},
    "regimes": {"results.json": '{"grid": {}}', "report.md": "regimes", "policies/p.json": "{}"},
    "models": {"results.json": "{}", "table.md": "models"},
    "play": {"play.json": "{}", "paths.png": "png", "trajectory.npz": "npz"},
}


def earlier_run(folder: Path, kind: str, marker: bool) -> Path:
    for name, text in EARLIER[kind].items():
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_text(text)
    (folder / "notes.txt").write_text("mine")
    if marker:
        (folder / outdir.MARKER_NAME).write_text(json.dumps({"command": kind, "settings": {}}))
    return folder


# (earlier run in the folder, with its marker?, the subcommand entering, resume, expected: "moved", "kept" or an error)
DOOR_CASES = [
    ("reproduce", False, "regimes", None, "moved"),          # regimes into a finished reproduce run: results moved aside
    ("reproduce", True, "models", False, "moved"),           # models likewise
    ("reproduce", False, "play", False, "moved"),
    ("compare", False, "reproduce", False, "moved"),
    ("reproduce", True, "compare", None, "moved"),           # the API's "continue if any" continues only a compare
    ("regimes", False, "regimes", None, "kept"),             # regimes' API default continues its own study
    ("compare", True, "compare", True, "kept"),
    ("reproduce", False, "reproduce", True, "kept"),
    ("reproduce --seeds", False, "reproduce --seeds", True, "kept"),
    ("reproduce", False, "compare", True, "holds the outputs of `pe-mujoco reproduce`, not of `pe-mujoco compare`"),
    ("compare", False, "reproduce", True, "holds the outputs of `pe-mujoco compare`, not of `pe-mujoco reproduce`"),
    ("play", True, "regimes", True, "holds the outputs of `pe-mujoco play`"),
    ("reproduce", False, "reproduce --seeds", True, "not of `pe-mujoco reproduce --seeds`"),
    (None, False, "compare", True, "nothing to resume"),
    (None, False, "regimes", True, "nothing to resume"),
]


@pytest.mark.parametrize("earlier, marker, command, resume, expected", DOOR_CASES)
def test_every_subcommand_enters_its_folder_through_the_same_door(tmp_path, earlier, marker, command, resume, expected):
    out = tmp_path / "out"
    out.mkdir()
    if earlier:
        earlier_run(out, earlier, marker)
    before = sorted(str(p.relative_to(out)) for p in out.rglob("*"))
    if expected not in ("moved", "kept"):
        with pytest.raises((outdir.ResumeMismatch, outdir.NothingToResume), match=re.escape(expected)):
            with outdir.door(out, command, settings={"x": 1}, resume=resume):
                raise AssertionError("entered")
        assert sorted(str(p.relative_to(out)) for p in out.rglob("*")) == before      # nothing moved, nothing written
        return
    with outdir.door(out, command, settings={"x": 1}, resume=resume):
        assert json.loads((out / outdir.LOCK_NAME).read_text())["command"] == command
    previous = [p for p in out.iterdir() if p.name.startswith("previous-")]
    if expected == "moved":
        assert len(previous) == 1
        for name, text in EARLIER[earlier].items():                  # the earlier run whole, in previous-*
            assert (previous[0] / name).read_text() == text and not (out / name).exists()
        assert json.loads((out / outdir.MARKER_NAME).read_text()) == {
            "command": command, "settings": {"x": 1}, "started": json.loads((out / outdir.MARKER_NAME).read_text())["started"]}
    else:
        assert previous == []
        for name, text in EARLIER[earlier].items():
            assert (out / name).read_text() == text
        assert json.loads((out / outdir.MARKER_NAME).read_text())["command"] == command
    assert (out / "notes.txt").read_text() == "mine"                # not a pe-mujoco output: left alone
    assert outdir.folder_kind(out) == command


@pytest.mark.parametrize("command", ["regimes", "models", "play", "reproduce", "compare"])
def test_no_subcommand_enters_a_folder_another_run_holds(tmp_path, command):
    out = earlier_run(tmp_path, "reproduce", False)
    with outdir.owned(out, "reproduce"):
        with pytest.raises(outdir.OutputFolderError, match="is in use by another run"):
            with outdir.door(out, command, resume=None):
                raise AssertionError("entered")
    assert (out / "results.json").read_text() == EARLIER["reproduce"]["results.json"]


def test_play_into_a_finished_reproduce_folder_moves_its_results_aside(tmp_path, capsys):
    out = earlier_run(tmp_path / "run", "reproduce", False)
    assert cli.main(["play", "--max-plays", "30", "--out", str(out), "--quiet"]) == 0
    previous = [p for p in out.iterdir() if p.name.startswith("previous-")]
    assert len(previous) == 1 and (previous[0] / "results.json").read_text() == EARLIER["reproduce"]["results.json"]
    assert (previous[0] / "policies" / "p.json").is_file() and not (out / "results.json").exists()
    assert json.loads((out / outdir.MARKER_NAME).read_text())["command"] == "play"
    assert (out / "play.json").is_file()


# (what stops the video write, the free space then, exit status, the one line expected on stderr)
VIDEO_CASES = [
    (BrokenPipeError(32, "Broken pipe"), 0, 2, "No space left on device"),         # ffmpeg on a full disk
    (OSError(28, "No space left on device"), 10**12, 2, "No space left on device"),
    (BrokenPipeError(32, "Broken pipe"), 10**12, 2, "the video encoder (ffmpeg) stopped: broken pipe"),
    (OSError("[Errno 32] Broken pipe\n\nFFMPEG COMMAND:\nffmpeg -y ...\n\nFFMPEG STDERR OUTPUT:\n"), 0, 2,
     "No space left on device"),                                                 # as imageio-ffmpeg raises it
    (KeyboardInterrupt(), 10**12, 130, "interrupted"),                              # Ctrl-C
    ("SIGTERM", 10**12, 130, "interrupted"),
]


@pytest.mark.parametrize("stop, free, status, message", VIDEO_CASES)
def test_a_video_that_fails_part_way_leaves_no_partial_file_and_one_line(tmp_path, monkeypatch, capfd, stop, free, status,
                                                                          message):
    from pe_mujoco.envs import gl, render
    video = tmp_path / "game.mp4"

    def write_chase_video(path, *_args, **_kwargs):
        play_module.partial_video(path).write_bytes(b"\0" * 1000)     # frames written so far
        for _ in range(11):                                              # the encoder's own lines, on fd 2
            os.write(2, b"av_interleaved_write_frame(): Broken pipe\n")
        if stop == "SIGTERM":
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)
            raise AssertionError("SIGTERM did not stop the video")
        raise stop
    monkeypatch.setattr(gl, "configure", lambda *_a: None)
    monkeypatch.setattr(render, "write_chase_video", write_chase_video)
    monkeypatch.setattr(shutil, "disk_usage", lambda _p: shutil._ntuple_diskusage(10**13, 10**13 - free, free))
    capfd.readouterr()
    assert cli.main(["play", "--max-plays", "20", "--video", str(video), "--quiet"]) == status
    lines = capfd.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], lines
    assert sorted(os.listdir(tmp_path)) == []                           # neither the video nor its partial file
    assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL            # the handler is gone with the video


def test_a_truncated_checkpoint_is_one_line_without_a_resource_warning(tmp_path):
    folder = Path(saved_run(tmp_path / "run", with_overrides(preset("quick"), TINY).to_dict()))
    (folder / "checkpoint").mkdir()
    whole = tmp_path / "whole.npz"
    np.savez(whole, a=np.arange(1000))
    (folder / "checkpoint" / "phase1.npz").write_bytes(whole.read_bytes()[:300])     # cut part way
    assert_one_line_error(run_cli("reproduce", "--resume", "--no-video", "--quiet", "--out", str(folder)),
                          "is not a readable .npz file")


# (argv, the line expected) on a machine of 1 GiB: each batch must fit in half of it, estimated before any work
MEMORY_CASES = [
    (["reproduce", "--no-video", "--set", "stage2.population=200000"], "stage2.population = 200,000 (a batch of 200,000 games)"),
    (["reproduce", "--no-video", "--mode", "physics", "--set", "reward_ga.population=3000"], "reward_ga.population = 3,000"),
    (["reproduce", "--no-video", "--set", "stage1.candidates=300", "--set", "stage1.population=300"],
     "stage1.candidates = 300 and validation_starts = 20 (a batch of 1,800,000 games)"),
    (["compare", "--set", "stage2.population=3000"], "stage2.population = 3,000"),          # compare plays physics too
    (["regimes", "--policies", "none", "--starts", "20000"], "--starts 20,000 (600 periods each)"),
]


@pytest.mark.parametrize("argv, message", MEMORY_CASES)
def test_a_batch_beyond_the_memory_is_refused_before_any_work(tmp_path, monkeypatch, capsys, guarded, argv, message):
    from pe_mujoco.study.runs import validation
    monkeypatch.setattr(validation, "memory_bytes", lambda: 2**30)
    out = tmp_path / "out"
    assert cli.main([*argv, "--out", str(out)]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and message in lines[0] and "GiB (half the memory) allowed here" in lines[0], lines
    assert not out.exists()


# --- environments refuse what is not a steering angle (issue 26, point 7) ----------------------
NOT_A_STEERING_ANGLE = [                       # (action, the message's words); each was accepted before
    ("0.1", "got the string '0.1'"),
    (0.1 + 0j, "got complex numbers"),
    (True, "got booleans"),
    (np.array([True]), "got booleans"),
    (np.zeros((1, 1)), r"must have shape \(1,\), got \(1, 1\)"),
    (np.zeros(2), r"must have shape \(1,\), got \(2,\)"),
    ([np.nan], "must be finite"),
    (None, "real numbers"),
]


def _views():
    import gymnasium as gym

    import pe_mujoco.gym  # noqa: F401
    from pe_mujoco import suite
    return {"dm_control": lambda: suite.load(),
            "single agent": lambda: suite.load(agent="pursuer"),
            "gymnasium": lambda: gym.make("pe_mujoco/PursuerChase-v0")}


def _step(view: str, env, action):
    if view == "dm_control":
        return env.step([action, np.zeros(1)])
    return env.step(action)


@pytest.mark.parametrize("view", ["dm_control", "single agent", "gymnasium"])
@pytest.mark.parametrize("action, message", NOT_A_STEERING_ANGLE)
def test_every_view_refuses_what_is_not_a_steering_angle_and_goes_on(view, action, message):
    env = _views()[view]()
    env.reset(seed=0) if view == "gymnasium" else env.reset()
    with pytest.raises(ValueError, match=message):
        _step(view, env, action)
    _step(view, env, np.array([0.1]))                   # nothing changed: the env still steps
    env.close()


def test_the_vector_env_refuses_what_is_not_a_steering_angle_naming_the_rows():
    from pe_mujoco.vector import ChaseVectorEnv
    envs = ChaseVectorEnv(4)
    envs.reset(seed=0)
    for action, message in [(np.zeros(4), r"shape \(4, 1\)"), (np.zeros((4, 1), dtype=complex), "complex"),
                            (np.full((4, 1), True), "booleans")]:
        with pytest.raises(ValueError, match=message):
            envs.step(action)
    bad = np.zeros((4, 1))
    bad[2] = np.nan
    with pytest.raises(ValueError, match=r"finite .*sub-environment\(s\) \[2\]"):
        envs.step(bad)
    envs.step(np.zeros((4, 1)))
    envs.close()


@pytest.mark.parametrize("call", ["step", "reset"])
def test_the_dm_control_env_refuses_to_run_after_close(call):
    from pe_mujoco import suite
    env = suite.load()
    env.reset()
    env.close()
    with pytest.raises(RuntimeError, match=f"{call}\\(\\) after close"):
        env.step([np.zeros(1), np.zeros(1)]) if call == "step" else env.reset()


@pytest.mark.parametrize("time_limit", [0, -1, float("nan"), "60", True])
def test_a_time_limit_that_is_not_a_positive_number_is_refused(time_limit):
    from pe_mujoco import suite
    with pytest.raises(ConfigError, match="time_limit must be a number of seconds > 0"):
        suite.load(time_limit=time_limit)


def test_the_aec_env_refuses_a_bad_pursuer_action_on_its_own_turn():
    from pe_mujoco.pettingzoo import env as aec_env
    env = aec_env()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="pursuer action must be finite"):
        env.step(np.array([np.nan]))
    assert env.agent_selection == "pursuer_0"            # not jammed: the pursuer acts again
    env.step(np.array([0.1]))
    env.step(np.array([0.0]))
    assert env.agent_selection == "pursuer_0" and env.rewards["pursuer_0"] == -env.rewards["evader_0"]
    env.close()


@pytest.mark.parametrize("quiet, shown", [(True, 0), (False, 1)])
def test_a_diverging_world_logs_at_most_one_mujoco_warning_line(quiet, shown):
    """dm_control logs a diverging world's MuJoCo warning once per step through absl: the CLI shows
    the first (none under --quiet); the game is reported as failed either way."""
    argv = [sys.executable, "-m", "pe_mujoco", "play", "--mode", "physics", "--set", "game.pursuer_speed=1000",
            "--set", "physics.sliding=allow", "--max-plays", "50", *(["--quiet"] if quiet else [])]
    result = subprocess.run(argv, capture_output=True, text=True, timeout=300)
    assert result.returncode == 1, result.stderr                       # a failed game: finished, status 1
    assert result.stderr.count("WARNING:absl") == shown, result.stderr
    assert "FAILED" in result.stdout + result.stderr
