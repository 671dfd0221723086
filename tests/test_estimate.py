"""The estimated time of a study (`compare --dry-run`, and the first line of a run): the work counted
by hand for a tiny configuration, the schedule, the scaling, and a dry run that checks its arguments
like a run and writes nothing."""
import math
import os
import subprocess
import sys

import pytest

from pe_mujoco import cli
from pe_mujoco.core.config import preset
from pe_mujoco.study.bench.speed import estimate
from pe_mujoco.study.runs import jobs as job_runner
from pe_mujoco.study.runs.validation import apply_overrides
from pe_mujoco.study.studies import compare

TINY = {"qlambda.episodes": 5, "qlambda.max_plays": 150, "stage1.iterations": 3, "stage1.population": 6, "stage1.plays": 60,
        "stage2.iterations": 2, "stage2.population": 4, "stage2.plays": 60, "reward_ga.iterations": 2,
        "reward_ga.population": 4, "reward_ga.plays": 60}
# made-up rates, so that the sums below are exact: one second per unit of each path
UNIT = estimate.Rates(threads=1, phase1_plays_per_s={"kinematic": 1.0, "physics": 1.0}, episode_s={"kinematic": 0.0, "physics": 0.0},
                      rollout_s={"kinematic": 0.0, "physics": 0.0}, fused_game_plays_per_s=1.0,
                      period_s={"kinematic": 0.0, "physics": 0.0}, game_period_s={"kinematic": 1.0, "physics": 1.0},
                      fit_evaluations_per_s=1.0, generation_s_per_row=0.0, substeps=5)


def tiny(mode="kinematic", **extra):
    return apply_overrides(preset("quick", mode=mode), {**TINY, **extra})


def by_stage(blocks, measure="game_plays"):
    totals = {}
    for block in blocks:
        totals[block.stage] = totals.get(block.stage, 0) + getattr(block, measure)
    return totals


def test_training_work_of_a_tiny_config_counted_by_hand():
    work = by_stage(estimate.train_work("qlbgfc", tiny()))
    # phase 1: 5 episodes of at most 150 plays; stage 1's round robin: the best min(10, 6) of each
    # population, 6 x 6 pairs from 20 starts, 60 plays; stage 2: 2 iterations of 4 games of 60 plays,
    # then its round robin among min(10, 4, parents = 2) candidates: 2 x 2 pairs x 20 starts x 60 plays
    assert work == {"phase1": 5 * 150, "stage1": 0, "stage1_select": 6 * 6 * 20 * 60, "stage2": 2 * 4 * 60,
                    "stage2_select": 2 * 2 * 20 * 60}
    fits = by_stage(estimate.train_work("qlbgfc", tiny()), "evaluations")
    assert fits["stage1"] == 2 * (3 + 1) * 6 * 121       # both robots, every generation and the first ranking, 121 states
    assert by_stage(estimate.train_work("reward_ga", tiny())) == {"reward_ga": 2 * 4 * 60, "reward_ga_select": 2 * 2 * 20 * 60}
    assert by_stage(estimate.train_work("qlambda", tiny())) == {"phase1": 750}
    last = estimate.train_work("reward_ga", tiny(**{"reward_ga.select": "last"}))
    assert by_stage(last) == {"reward_ga": 480}                                 # no round robin to pick the controller


def test_physics_work_counts_mujoco_steps_and_takes_the_batched_loop():
    config = tiny("physics")
    substeps = config.physics.substeps(config.game.control_period)
    blocks = estimate.train_work("reward_ga", config)
    assert {b.path for b in blocks if b.game_plays} == {"stepped"}
    assert sum(b.mujoco_steps for b in blocks) == substeps * (480 + 4800)
    assert sum(b.periods for b in blocks if b.stage == "reward_ga") == 2 * 60       # 2 iterations of 60 periods


def test_evaluation_work_counted_by_hand():
    config = apply_overrides(tiny(), {"eval_plays": 100})
    blocks = estimate.eval_work(config, train_modes=("kinematic", "physics"), techniques=compare.TECHNIQUES)
    # self-play: classical once, 3 learned techniques x 2 training modes = 7; cross-play 4 x 4 = 16;
    # of those the 4 fuzzy pairs (reward_ga, qlbgfc) are compiled games in kinematic mode
    paths = {b.path: b.batches for b in blocks}
    assert paths == {"stepped": 7 + 12, "fused": 4}
    assert sum(b.game_plays for b in blocks) == (7 + 16) * 25 * 100
    physics = estimate.eval_work(apply_overrides(tiny("physics"), {"eval_plays": 100}), ("kinematic", "physics"), compare.TECHNIQUES)
    assert {b.path: b.batches for b in physics} == {"stepped": 23}


def test_job_work_is_read_from_the_jobs_of_a_study(tmp_path):
    train, evaluate = compare.study_jobs(tmp_path, 2, "quick", 150, TINY, modes=("kinematic",), techniques=compare.TECHNIQUES)
    assert [estimate.job_label(j) for j in train] == ["train qlbgfc in kinematic", "train reward_ga in kinematic"] * 2
    work = [sum(b.game_plays for b in estimate.job_work(j)) for j in train + evaluate]
    assert work[:2] == [750 + 43200 + 480 + 4800, 480 + 4800]
    assert work[4] == (4 + 16) * 25 * 150                # self-play 1 + 3 x 1 training mode, cross-play 16


def test_makespan_takes_the_jobs_in_order_on_the_first_free_worker():
    assert estimate.makespan([3, 1, 1, 1], 2) == 3              # 3 | 1 + 1 + 1
    assert estimate.makespan([1, 1, 1, 3], 2) == 4              # 1 + 1 | 1 + 3
    assert estimate.makespan([2, 2, 2], 8) == 2 and estimate.makespan([2, 2, 2], 1) == 6
    assert estimate.makespan([], 4) == 0.0


def test_more_jobs_at_once_than_cores_slow_each_down():
    assert estimate.phase_seconds([4, 4], workers=2, cores=2, threads=1, pool=False) == 4
    assert estimate.phase_seconds([4, 4], workers=2, cores=1, threads=1, pool=False) == 8       # two on one core
    assert estimate.phase_seconds([4], workers=2, cores=2, threads=1, pool=True) == 4             # one job: in-process
    assert estimate.phase_seconds([4, 4], workers=2, cores=2, threads=1, pool=True) == 4 + estimate.WORKER_START_S


def study(tmp_path, seeds, modes=("kinematic",), workers=1, rates=UNIT, fractions=None):
    train, evaluate = compare.study_jobs(tmp_path, seeds, "quick", 150, TINY, modes=modes, techniques=compare.TECHNIQUES)
    return estimate.study_estimate(train, evaluate, workers=workers, threads=1, cores=2, rates=rates, fractions=fractions)


def test_the_estimate_is_the_work_at_the_rates_and_doubling_seeds_doubles_it(tmp_path):
    one, two = study(tmp_path, 1), study(tmp_path, 2)
    ones = {stage: 1.0 for stage in estimate.PLAY_FRACTION["quick"]}
    upper = study(tmp_path, 1, fractions=ones)
    work = sum(b.game_plays + b.evaluations for j in one.jobs for b in j.blocks)     # one second per unit
    assert upper.expected_s == upper.upper_s == pytest.approx(work + estimate.REPORT_S)
    assert one.expected_s < one.upper_s == pytest.approx(upper.upper_s)
    assert two.upper_s - estimate.REPORT_S == pytest.approx(2 * (one.upper_s - estimate.REPORT_S))
    assert two.expected_s - estimate.REPORT_S == pytest.approx(2 * (one.expected_s - estimate.REPORT_S))
    assert len(two.jobs) == 2 * len(one.jobs) and two.train_jobs == 4


def test_finished_jobs_cost_nothing(tmp_path):
    train, evaluate = compare.study_jobs(tmp_path, 2, "quick", 150, TINY, modes=("kinematic",), techniques=compare.TECHNIQUES)
    full = estimate.study_estimate(train, evaluate, workers=1, threads=1, cores=2, rates=UNIT, out=tmp_path)
    for job in train[:2]:
        job_runner.result_path(tmp_path, job).parent.mkdir(parents=True)
        job_runner.result_path(tmp_path, job).write_text("{}")
    rest = estimate.study_estimate(train, evaluate, workers=1, threads=1, cores=2, rates=UNIT, out=tmp_path)
    assert len(rest.pending) == len(full.jobs) - 2
    assert rest.upper_s == pytest.approx(full.upper_s - full.jobs[0].upper_s - full.jobs[1].upper_s)
    assert "the 4 of 6 jobs not finished (2 are)" in rest.line()


def test_durations_read_as_people_say_them():
    assert [estimate.format_duration(s) for s in (4.24, 45, 750, 6000, 3 * 86400 + 4 * 3600)] == [
        "4.2 s", "45 s", "12 min 30 s", "1 h 40 min", "3 d 4 h"]


def test_calibration_measures_positive_rates_here():
    config = tiny()
    rates = estimate.calibrate(config, ["kinematic"], threads=1)
    speeds = [rates.phase1_plays_per_s["kinematic"], rates.fused_game_plays_per_s, rates.fit_evaluations_per_s,
              1.0 / rates.generation_s_per_row]
    assert all(math.isfinite(v) and v > 0 for v in speeds)
    # per-call costs, clamped at 0 (a difference of two timings); the period of the loop is never free
    overheads = [rates.period_s["kinematic"], rates.episode_s["kinematic"], rates.rollout_s["kinematic"]]
    assert all(math.isfinite(v) and v >= 0 for v in overheads)
    assert rates.period_s["kinematic"] + rates.game_period_s["kinematic"] > 0
    assert rates.seconds > 0


def test_a_run_logs_the_estimate_before_its_first_job(tmp_path, monkeypatch):
    class Stop(Exception):
        pass

    def stop(*_args, **_kwargs):
        raise Stop
    monkeypatch.setattr(estimate, "calibrate", lambda *a, **k: UNIT)
    monkeypatch.setattr(job_runner, "run_jobs", stop)
    lines = []
    with pytest.raises(Stop):
        compare.run(tmp_path / "study", seeds=1, modes=("kinematic",), workers=1, overrides=TINY, quiet=False,
                    resume=False, log=lines.append)
    assert len(lines) == 1 and lines[0].startswith("estimated ") and "upper bound" in lines[0]
    quiet = []
    monkeypatch.setattr(estimate, "calibrate", lambda *a, **k: pytest.fail("a quiet run calibrated"))
    with pytest.raises(Stop):
        compare.run(tmp_path / "quiet", seeds=1, modes=("kinematic",), workers=1, overrides=TINY, resume=False, log=quiet.append)
    assert quiet == []                                  # quiet: no estimate, no calibration


@pytest.mark.parametrize("argv, message", [
    (["--seeds", "0"], "--seeds must be an integer in [1, 1000]"),
    (["--jobs", "0"], "--jobs must be an integer in [1, "),
    (["--horizon", "inf"], "--horizon must be"),
    (["--backend", "slurm"], "backend must be one of"),
    (["--address", "x:1"], "--address goes with --backend ray"),
    (["--seed", "3"], "has no --seed"),
    (["--mode", "physics"], "has no --mode"),
    (["--scale", "huge"], "scale must be one of"),
    (["--set", "qlambda.episodes=many"], "qlambda.episodes must be an integer"),
])
def test_a_dry_run_refuses_what_a_run_refuses_before_measuring(tmp_path, capsys, monkeypatch, argv, message):
    monkeypatch.setattr(estimate, "calibrate", lambda *a, **k: pytest.fail("measured before the arguments were checked"))
    for command in ("compare", "sweep"):
        status = cli.main([command, "--out", str(tmp_path / "out"), "--dry-run", *argv])
        err = capsys.readouterr().err.strip().splitlines()
        assert status == 2 and len(err) == 1 and message in err[0], (status, err)
    assert not (tmp_path / "out").exists()


def test_a_dry_run_into_a_file_or_a_foreign_study_is_refused(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(estimate, "calibrate", lambda *a, **k: UNIT)
    (tmp_path / "a_file").write_text("x")
    assert cli.main(["compare", "--dry-run", "--out", str(tmp_path / "a_file")]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err
    (tmp_path / "study").mkdir()
    (tmp_path / "study" / "study.json").write_text('{"seeds": 9}')
    assert cli.main(["compare", "--dry-run", "--resume", "--out", str(tmp_path / "study"), *sets(TINY)]) == 2
    assert "--seeds 5 (the study has 9)" in capsys.readouterr().err


def sets(overrides):
    return [a for k, v in overrides.items() for a in ("--set", f"{k}={v}")]


def test_cli_dry_run_prints_the_estimate_and_writes_nothing(tmp_path):
    existing = tmp_path / "existing"
    existing.mkdir()
    (existing / "notes.txt").write_text("mine")
    before = sorted(os.listdir(tmp_path))
    for out in (tmp_path / "new" / "study", existing):
        result = subprocess.run([sys.executable, "-m", "pe_mujoco", "compare", "--dry-run", "--out", str(out), "--seeds", "2",
                                 "--modes", "kinematic", "--quiet", *sets(TINY)], capture_output=True, text=True, timeout=300)
        assert result.returncode == 0, result.stderr
        lines = result.stdout.splitlines()
        assert lines[0].startswith("compare --dry-run (2 seeds, quick") and "estimated" in lines[0], result.stdout
        assert "upper bound" in lines[0] and "6 jobs (4 training, 2 evaluation)" in lines[0]
        assert any("per job: train qlbgfc in kinematic x2" in line for line in lines)
        assert lines[-1].strip().startswith("nothing was run or written")
    assert sorted(os.listdir(tmp_path)) == before                   # no folder created
    assert os.listdir(existing) == ["notes.txt"]                    # no lock, no study.json, nothing moved aside


def test_the_mujoco_floor_is_the_physics_steps_at_the_open_loop_rate_counted_by_hand():
    config = tiny("physics")
    substeps = config.physics.substeps(config.game.control_period)
    rates = estimate.Rates(threads=2, substeps=substeps, open_loop_steps_per_s=1000.0)      # 500 steps/s a core
    blocks = estimate.train_work("qlbgfc", config)
    fractions = {"phase1": 0.5, "stage1_select": 1.0, "stage2": 0.25, "stage2_select": 1.0}
    # Q(lambda)'s one game on one core; the batched games on both; the stage 1 fit has no MuJoCo steps
    phase1 = 0.5 * 750 * substeps / 500.0
    batched = (1.0 * 6 * 6 * 20 * 60 + 0.25 * 2 * 4 * 60 + 1.0 * 2 * 2 * 20 * 60) * substeps / 1000.0
    assert estimate.mujoco_floor_seconds(blocks, rates, fractions) == pytest.approx(phase1 + batched)
    assert estimate.mujoco_floor_seconds(estimate.train_work("qlbgfc", tiny()), rates, fractions) == 0.0   # kinematic
    # a study: its steps shared over every core, but never under its slowest job alone
    one = estimate.mujoco_floor_seconds(blocks, rates, fractions, cores=1)
    assert estimate.study_floor_seconds([blocks] * 4, rates, fractions, cores=2, threads=1) == pytest.approx(4 * one / 2)
    assert estimate.study_floor_seconds([blocks], rates, fractions, cores=8, threads=1) == pytest.approx(one)
