"""The estimated time of a study (`compare --dry-run`, and the first line of a run) and the ETA a
running study updates as its jobs finish: the work each job counts from its configuration, checked
by hand for a tiny configuration; the schedule; the floor; a calibration that measures real rates;
and a dry run that checks its arguments like a run and writes nothing."""
import math
import os
import subprocess
import sys

import pytest

from pe_mujoco import cli
from pe_mujoco.core.config import preset
from pe_mujoco.study.bench import estimate
from pe_mujoco.study.pipeline.work import train_work
from pe_mujoco.study.runs import jobs as job_runner
from pe_mujoco.study.runs.validation import apply_overrides
from pe_mujoco.study.studies import compare

TINY = {"qlambda.episodes": 5, "qlambda.max_plays": 150, "stage1.iterations": 3, "stage1.population": 6, "stage1.plays": 60,
        "stage2.iterations": 2, "stage2.population": 4, "stage2.plays": 60, "reward_ga.iterations": 2,
        "reward_ga.population": 4, "reward_ga.plays": 60}


def tiny(mode="kinematic", **extra):
    return apply_overrides(preset("quick", mode=mode), {**TINY, **extra})


def unit_rates(jobs, seconds_per_unit=1.0, mujoco_share=0.0) -> estimate.Rates:
    """Made-up rates, so that the sums below are exact: `seconds_per_unit` for every stage of every kind."""
    return estimate.Rates({job.kind: {stage: seconds_per_unit for stage in job.work} for job in jobs},
                          {job.kind: mujoco_share for job in jobs}, seconds=0.5)


def test_training_work_of_a_tiny_config_counted_by_hand():
    # phase 1: 5 episodes of at most 150 plays. Stage 1's fit: both robots' 11 x 11 = 121 states, for
    # the first population of 6 and each of 3 generations' 6 - 3 parents = 3 children. Its round robin:
    # the best min(10, 6) of each population, 6 x 6 pairs from 20 starts of 60 plays. Stage 2: 2
    # generations of 4 games of 60 plays, then its round robin among min(10, 4, parents 2) = 2 a side.
    assert train_work("qlbgfc", tiny()) == {"phase1": 5 * 150, "stage1": 2 * 121 * (6 + 3 * 3),
                                            "stage1_validation": 6 * 6 * 20 * 60, "stage2": 2 * 4 * 60 + 2 * 2 * 20 * 60}
    assert train_work("reward_ga", tiny()) == {"reward_ga": 2 * 4 * 60 + 2 * 2 * 20 * 60}
    assert train_work("qlambda", tiny()) == {"phase1": 750}
    assert train_work("reward_ga", tiny(**{"reward_ga.select": "last"})) == {"reward_ga": 480}    # no round robin
    assert train_work("qlbgfc", tiny("physics")) == train_work("qlbgfc", tiny())                  # the same games


def test_evaluation_work_counted_by_hand():
    config = apply_overrides(tiny(), {"eval_plays": 100})
    # self-play: classical once, 3 learned techniques x 2 training modes = 7; cross-play 4 x 4 = 16;
    # each from the 25 evaluation starts, for 100 periods at most
    starts = len(compare.evaluation_starts(config.game.eval_evader_start))
    assert starts == 25
    assert compare.eval_work(config, ("kinematic", "physics"), compare.TECHNIQUES) == {"evaluation": (7 + 16) * 25 * 100}
    assert compare.eval_work(config, ("kinematic",), compare.TECHNIQUES) == {"evaluation": (4 + 16) * 25 * 100}


def test_every_job_of_a_study_carries_its_kind_and_its_work(tmp_path):
    train, evaluate = compare.study_jobs(tmp_path, 2, "quick", 150, TINY, modes=("kinematic",), techniques=compare.TECHNIQUES)
    assert [j.kind for j in train] == ["train qlbgfc in kinematic", "train reward_ga in kinematic"] * 2
    assert [j.kind for j in evaluate] == ["evaluate in kinematic"] * 2
    assert train[0].work == train_work("qlbgfc", tiny()) and train[0].units == sum(train_work("qlbgfc", tiny()).values())
    assert evaluate[0].work == {"evaluation": (4 + 16) * 25 * 150}
    with pytest.raises(ValueError, match="train_job or eval_job"):
        compare.job_work("os:getcwd", {"config": tiny().to_dict()})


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
    assert estimate.phase_seconds([], workers=2, cores=2, threads=1, pool=True) == 0.0


def plan(tmp_path, seeds, workers=1, modes=("kinematic",)):
    return compare.plan(tmp_path / "study", seeds=seeds, modes=modes, workers=workers, overrides=TINY)


def test_the_estimate_is_the_work_at_the_rates_and_doubling_seeds_doubles_it(tmp_path):
    one, two = plan(tmp_path, 1), plan(tmp_path, 2)
    rates = unit_rates(two.train + two.evaluate, seconds_per_unit=1e-3)
    first, second = (estimate.study_estimate(p, rates=rates, cores=2) for p in (one, two))
    work = sum(job.units for job in one.train + one.evaluate)
    assert first.total_s == pytest.approx(1e-3 * work + estimate.REPORT_S)           # one worker: every job in turn
    assert second.total_s - estimate.REPORT_S == pytest.approx(2 * (first.total_s - estimate.REPORT_S))
    assert first.floor_s == 0.0 and "MuJoCo alone" not in first.line()               # kinematic: no floor
    assert first.line().startswith(f"estimated {job_runner.format_duration(first.total_s)} for 3 jobs "
                                   "(2 training, 1 evaluation), 1 at a time on 2 cores")
    lines = first.lines()
    assert lines[0] == first.line() and any(line.startswith("train qlbgfc in kinematic x1: ") for line in lines)


def test_two_workers_share_the_jobs_of_each_phase(tmp_path):
    study = plan(tmp_path, 2, workers=2)
    rates = unit_rates(study.train + study.evaluate, seconds_per_unit=1e-3)
    seconds = {job.name: 1e-3 * job.units for job in study.train + study.evaluate}
    train = estimate.makespan([seconds[j.name] for j in study.train], 2)
    evaluate = estimate.makespan([seconds[j.name] for j in study.evaluate], 2)
    expected = estimate.REPORT_S + 2 * estimate.WORKER_START_S + train + evaluate
    assert estimate.study_estimate(study, rates=rates, cores=2).total_s == pytest.approx(expected)


def test_finished_jobs_cost_nothing(tmp_path):
    study = plan(tmp_path, 2)
    rates = unit_rates(study.train + study.evaluate, seconds_per_unit=1e-3)
    full = estimate.study_estimate(study, rates=rates, cores=2)
    for job in study.train[:2]:
        job_runner.result_path(study.out, job).parent.mkdir(parents=True, exist_ok=True)
        job_runner.result_path(study.out, job).write_text("{}")
    rest = estimate.study_estimate(study, resume=True, rates=rates, cores=2)
    assert rest.done == {job.name for job in study.train[:2]}
    assert rest.total_s == pytest.approx(full.total_s - sum(full.seconds[j.name] for j in study.train[:2]))
    assert "the 4 of 6 jobs not finished (2 are)" in rest.line()
    assert estimate.study_estimate(study, resume=False, rates=rates, cores=2).total_s == pytest.approx(full.total_s)


def test_the_mujoco_floor_is_the_share_inside_mujoco_over_every_core(tmp_path):
    study = plan(tmp_path, 2, modes=("physics",))
    jobs = study.train + study.evaluate
    rates = unit_rates(jobs, seconds_per_unit=1e-3, mujoco_share=0.5)
    inside = [0.5 * 1e-3 * job.units for job in jobs]
    assert estimate.floor_seconds(jobs, rates, cores=2, threads=1) == pytest.approx(max(sum(inside) / 2, max(inside)))
    assert estimate.floor_seconds(jobs[:1], rates, cores=8, threads=1) == pytest.approx(inside[0])   # never under one job
    assert estimate.floor_seconds(jobs, unit_rates(jobs), cores=2, threads=1) == 0.0                  # none inside MuJoCo


def test_durations_read_as_people_say_them():
    assert [job_runner.format_duration(s) for s in (4.24, 45, 750, 6000, 3 * 86400 + 4 * 3600, math.inf)] == [
        "4.2 s", "45 s", "12 min 30 s", "1 h 40 min", "3 d 4 h", "unknown"]


def test_the_eta_comes_from_the_finished_jobs_of_each_kind():
    jobs = [job_runner.Job(f"a{i}", "x:y", kind="a", work={"games": 10}) for i in range(4)] + [
        job_runner.Job("b0", "x:y", kind="b", work={"games": 100})]
    eta = job_runner.Eta(jobs, workers=2)
    assert eta.remaining_s(1.0) is None and eta.text(1.0) == "ETA after the first a"
    eta.finished(jobs[0], 4.0)                  # 0.4 s a unit of kind a; kind b: none finished yet
    assert eta.remaining_s(4.0) is None and eta.text(4.0) == "ETA after the first b"
    eta.finished(jobs[4], 20.0)                 # 0.2 s a unit of kind b
    # at 20 s: 3 jobs of a left, 3 x 10 x 0.4 = 12 s of work, less what the 2 workers did beyond the
    # finished jobs' 24 s (2 x 20 - 24 = 16 s in flight, more than is left): nothing left
    assert eta.remaining_s(20.0) == 0.0
    # at 12 s: 2 x 12 - 24 = 0 s in flight; 12 s of work over 2 workers
    assert eta.remaining_s(12.0) == pytest.approx(6.0) and eta.text(12.0) == "ETA 6.0 s"
    for job in jobs[1:4]:
        eta.finished(job, 4.0)
    assert eta.remaining_s(30.0) == 0.0


def ticking_job(folder, *, seconds: float = 0.0):
    """A job function for the runner (imported by name, in this process: one worker)."""
    return {"slept_s": seconds}


def test_the_runner_logs_each_finished_job_with_the_eta(tmp_path):
    jobs = [job_runner.Job(f"j{i}", f"{__name__}:ticking_job", kind="tick", work={"ticks": 1}) for i in range(3)]
    lines = []
    results = job_runner.run_jobs(jobs, tmp_path, workers=1, log=lines.append, desc="ticks")
    assert [r["job"] for r in results] == ["j0", "j1", "j2"]
    assert [line.split(" done in ")[0] for line in lines] == ["ticks: j0", "ticks: j1", "ticks: j2"]
    assert "(1 of 3); ETA " in lines[0] and lines[-1].endswith("(3 of 3); ETA 0.0 s")
    assert job_runner.run_jobs(jobs, tmp_path, workers=1, log=lines.append) and len(lines) == 3   # all done: no lines


def test_calibration_measures_positive_rates_for_every_stage_here(tmp_path):
    study = plan(tmp_path, 1)
    rates = estimate.calibrate(study.train + study.evaluate, threads=1)
    for job in study.train + study.evaluate:
        per_unit = rates.seconds_per_unit[job.kind]
        assert set(per_unit) == set(job.work)
        assert all(math.isfinite(v) and v > 0 for v in per_unit.values()), (job.kind, per_unit)
        assert rates.mujoco_share[job.kind] == 0.0                      # kinematic: no MuJoCo call
    assert rates.seconds > 0
    assert not study.out.exists()                                       # the tiny runs ran elsewhere


def test_a_run_hands_its_plan_to_before_jobs_before_its_first_job(tmp_path, monkeypatch):
    class Stop(Exception):
        pass

    def stop(*_args, **_kwargs):
        raise Stop
    monkeypatch.setattr(job_runner, "run_jobs", stop)
    plans = []
    with pytest.raises(Stop):
        compare.run(tmp_path / "study", seeds=1, modes=("kinematic",), workers=1, overrides=TINY, resume=False,
                    log=lambda _line: None, before_jobs=plans.append)
    assert len(plans) == 1 and [j.kind for j in plans[0].train] == ["train qlbgfc in kinematic", "train reward_ga in kinematic"]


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


def sets(overrides):
    return [a for k, v in overrides.items() for a in ("--set", f"{k}={v}")]


def test_a_dry_run_into_a_file_or_a_foreign_study_is_refused(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(estimate, "calibrate", lambda jobs, **k: unit_rates(jobs))
    (tmp_path / "a_file").write_text("x")
    assert cli.main(["compare", "--dry-run", "--out", str(tmp_path / "a_file")]) == 2
    assert "is a file, not a folder" in capsys.readouterr().err
    (tmp_path / "study").mkdir()
    (tmp_path / "study" / "study.json").write_text('{"seeds": 9}')
    assert cli.main(["compare", "--dry-run", "--resume", "--out", str(tmp_path / "study"), *sets(TINY)]) == 2
    assert "--seeds 5 (the study has 9)" in capsys.readouterr().err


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
        assert "6 jobs (4 training, 2 evaluation)" in lines[0] and "rates from a tiny run of each kind of job" in lines[0]
        assert any(line.strip().startswith("train qlbgfc in kinematic x2: ") for line in lines)
        assert lines[-1].strip().startswith("nothing was run or written")
    assert sorted(os.listdir(tmp_path)) == before                   # no folder created
    assert os.listdir(existing) == ["notes.txt"]                    # no lock, no study.json, nothing moved aside


# --- the team-size study (`pe-mujoco teams --dry-run`) ----------------------------------------------
def team_plan(tmp_path, **arguments):
    from pe_mujoco.study.studies import teams
    return teams.plan(tmp_path / "teams", **{"sizes": ["1v1", "2v1"], "seeds": 1, "workers": 1, **arguments})


def test_a_team_studys_jobs_count_their_work_by_hand(tmp_path):
    study = team_plan(tmp_path, modes=["kinematic", "physics"])
    kinds = {job.name: job.kind for job in study.train + study.evaluate}
    assert kinds["train_qlbgfc_2v1_physics_s0"] == "train qlbgfc 2v1 in physics"       # the size is in the kind
    assert kinds["eval_2v1_physics_collide_s0"] == "evaluate 2v1 in physics+collide"
    work = {job.name: job.work for job in study.train + study.evaluate}
    # quick: 10 held-out starts of 30 s (300 periods); matchups: the classical team against 2 stock
    # evaders, then 3 learned techniques x 2 training modes x (team-trained, 1v1-transferred) x 3 evaders
    assert work["eval_2v1_kinematic_s0"] == {"evaluation": (2 + 3 * 2 * 2 * 3) * 10 * 300}
    # the study's quick budget: stage 2 of 16 generations of 16 games of 300 plays, then a round
    # robin of 4 x 4 candidates from 10 starts; stage 1's round robin the same
    assert work["train_qlbgfc_2v1_physics_s0"]["stage2"] == 16 * 16 * 300 + 4 * 4 * 10 * 300
    assert work["train_qlbgfc_2v1_physics_s0"]["stage1_validation"] == 4 * 4 * 10 * 300
    assert work["train_reward_ga_1v1_kinematic_s0"] == {"reward_ga": 16 * 16 * 300 + 4 * 4 * 10 * 300}
    assert work["train_qlbgfc_1v1_physics_s0"]["phase1"] == 60 * 1000          # 60 episodes of 1000 plays at most
    paper = team_plan(tmp_path, scale="paper", modes=["kinematic"], techniques=["qlbgfc"])
    assert paper.settings["starts"] == 40 and paper.settings["horizon_s"] == 60.0
    assert {j.name: j.work for j in paper.evaluate}["eval_2v1_kinematic_s0"] == {"evaluation": (2 + 1 * 1 * 2 * 3) * 40 * 600}
    assert {j.name: j.work for j in paper.train}["train_qlbgfc_2v1_kinematic_s0"] == train_work("qlbgfc", preset("paper"))
    for job in study.train + study.evaluate:
        assert estimate.count_work(job.function, job.kwargs) == job.work    # what a tiny run recounts


def test_a_team_calibration_measures_every_kind_and_mujocos_share_in_physics(tmp_path):
    tiny_team = {**TINY, "stage1.validation_starts": 2, "stage1.candidates": 2, "stage2.validation_starts": 2,
                 "stage2.candidates": 2, "reward_ga.validation_starts": 2, "reward_ga.candidates": 2}
    study = team_plan(tmp_path, sizes=["2v1"], modes=["kinematic", "physics"], techniques=["reward_ga"], starts=3,
                      horizon_s=5.0, overrides=tiny_team)
    rates = estimate.calibrate(study.train + study.evaluate, threads=1)
    for job in study.train + study.evaluate:
        assert all(math.isfinite(v) and v > 0 for v in rates.seconds_per_unit[job.kind].values()), job.kind
        share = rates.mujoco_share[job.kind]
        assert (0.0 < share <= 1.0) if "physics" in job.kind else share == 0.0, (job.kind, share)
    assert not study.out.exists()


def test_a_team_dry_run_prints_the_estimate_and_writes_nothing(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(estimate, "calibrate", lambda jobs, **k: unit_rates(jobs))
    out = tmp_path / "teams"
    assert cli.main(["teams", "--dry-run", "--out", str(out), "--sizes", "1v1,2v1", "--seeds", "2", "--modes", "kinematic",
                     "--jobs", "1"]) == 0
    printed = capsys.readouterr().out
    # 2 seeds x (1v1, 2v1) x 2 trainers = 8 trainings; 2 seeds x 2 sizes = 4 evaluations
    assert "for 12 jobs (8 training, 4 evaluation)" in printed and "evaluate 2v1 in kinematic x2" in printed
    assert "nothing was run or written" in printed and not out.exists()
    assert cli.main(["teams", "--dry-run", "--out", str(out), "--sizes", "2x1"]) == 2
    assert "--sizes takes team sizes" in capsys.readouterr().err
