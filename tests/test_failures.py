"""A failure is an outcome of its own: a diverged or invalid world is never a capture or an escape."""
import json
import math
import warnings

import numpy as np
import pytest

from pe_mujoco import BatchedGame, GameConfig, suite
from pe_mujoco.cli import main
from pe_mujoco.control.policies import ClassicalPolicy
from pe_mujoco.control.rollout import play_games
from pe_mujoco.core.config import EVADER, PURSUER, PhysicsConfig, RunConfig
from pe_mujoco.learn.coevolution import capture_time_fitness, reward_fitness
from pe_mujoco.study import metrics as stats
from pe_mujoco.study.studies.play import evaluate_pair

FAST = GameConfig(pursuer_speed=1000.0)               # the drive servo cannot hold it: MuJoCo blows up ...
AS_SET = PhysicsConfig(sliding="allow")                # ... at the 20 ms step (physics.sliding would refine it)


class NaNAfter:
    """A simulator whose poses become NaN after `periods` periods (any mode's blow-up, seen by the game)."""

    fused_kernels = False

    def __init__(self, batch_size, periods, rows=None):
        from pe_mujoco.core.kinematic import KinematicSimulator
        self.inner, self.periods, self.count = KinematicSimulator(GameConfig(), batch_size), periods, 0
        self.rows = np.ones(batch_size, dtype=bool) if rows is None else np.asarray(rows)
        self.poses = self.inner.poses

    def set_poses(self, poses):
        self.inner.set_poses(poses)
        self.count = 0

    def advance(self, steering, active):
        poses, fraction = self.inner.advance(steering, active)
        self.count += 1
        if self.count >= self.periods:
            poses[active & self.rows] = np.nan
        return poses, fraction

    def close(self):
        pass


def _classical(game):
    return ClassicalPolicy(PURSUER, game), ClassicalPolicy(EVADER, game)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("mode", ["physics", "non-finite poses", "overflowing kinematic start"])
def test_a_diverged_world_is_failed_not_captured_nor_escaped(mode):
    config = FAST if mode == "physics" else GameConfig()
    simulator = NaNAfter(2, periods=3) if mode == "non-finite poses" else None
    starts = np.array([[1e154, 0.0], [3.0, -1e200]]) if mode.startswith("overflowing") else np.array([[6.0, 7.0], [3.0, -4.0]])
    game = BatchedGame(config, 2, "physics" if mode == "physics" else "kinematic", AS_SET, simulator=simulator)
    try:
        rollout = play_games(game, *_classical(config), starts, 40)
    finally:
        game.close()
    assert rollout.failed.all(), rollout.capture_time
    assert not rollout.captured.any() and not rollout.escaped.any()
    assert np.isnan(rollout.capture_time).all()
    assert all(reason for reason in rollout.failure_reason)
    assert rollout.outcomes() == ["failed", "failed"]
    assert rollout.plays.max() < 40                   # the game ended on the period it failed


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_a_failed_evaluation_is_reported_with_its_reason():
    capture, path, failure = evaluate_pair(RunConfig(game=FAST, mode="physics", eval_plays=30, physics=AS_SET), *_classical(FAST),
                                            (6.0, 7.0))
    assert capture is None and "diverged" in failure
    capture, path, failure = evaluate_pair(RunConfig(eval_plays=300), *_classical(GameConfig()), (6.0, 7.0))
    assert failure is None and capture == pytest.approx(18.36, abs=0.05)


def test_non_finite_starts_are_refused_naming_the_parameter():
    game = BatchedGame(GameConfig(), 1)
    with pytest.raises(ValueError, match="pursuer_starts"):
        game.reset(np.array([[6.0, 7.0]]), 10, pursuer_starts=np.array([[0.0, 0.0, math.nan]]))
    with pytest.raises(ValueError, match="evader_starts"):
        game.reset(np.array([[math.inf, 7.0]]), 10)


def test_failed_games_are_counted_apart_from_the_rate():
    times = [1.0, math.nan, math.nan, 2.0]
    entry = stats.capture_rate(times, failed=[False, False, True, False])
    assert entry == {"captured": 2, "escaped": 1, "failed": 1, "games": 4, "rate": pytest.approx(2 / 3)}


def test_failed_games_rank_last_for_both_populations():
    class FakeRollout:
        capture_time = np.array([5.0, np.nan, np.nan])
        failed = np.array([False, False, True])
        captured = np.isfinite(capture_time) & ~failed
        reward_sum = np.array([[1.0, -1.0], [0.5, -0.5], [9.0, -9.0]])
    pursuer, evader = capture_time_fitness(60.0)(FakeRollout)
    assert pursuer.tolist() == [5.0, 60.0, math.inf]          # minimised: the failure is worst
    assert evader.tolist() == [5.0, 60.0, -math.inf]          # maximised: the failure is worst
    pursuer, evader = reward_fitness(FakeRollout)
    assert pursuer[2] == -math.inf and evader[2] == -math.inf


def test_the_cli_reports_a_failed_game_and_exits_non_zero(capsys):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        status = main(["play", "--mode", "physics", "--max-plays", "30", "--set", "game.pursuer_speed=1000",
                       "--set", "physics.sliding=allow"])
    out = capsys.readouterr().out
    assert status == 1
    assert "FAILED" in out and "captured" not in out and "escaped" not in out


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_the_dm_control_task_ends_a_failed_episode_as_a_failure():
    # kept at the 20 ms step (physics.sliding = allow) the drive blows up at 1000 m/s; the refined 0.125 ms step
    # (sliding = refine) would hold it
    env = suite.load(mode="physics", evader_start=(6.0, 7.0, 0.0), pursuer_speed=1000.0, physics={"sliding": "allow"})
    try:
        step = env.reset()
        for _ in range(30):
            step = env.step([np.zeros(1), np.zeros(1)])
            if step.last():
                break
        assert step.last() and step.discount == 1.0            # not a capture (discount 0)
        assert env.task.failed and not env.task.game.captured[0]
    finally:
        env.close()


def test_one_failed_game_does_not_stop_the_others():
    """Game 0's world fails; its NaN observation gives NaN steering, which a frozen game ignores,
    and game 1 plays on to its own capture."""
    config = GameConfig()
    game = BatchedGame(config, 2, simulator=NaNAfter(2, periods=3, rows=[True, False]))
    rollout = play_games(game, *_classical(config), np.array([[6.0, 7.0], [6.0, 7.0]]), 400)
    assert rollout.outcomes() == ["failed", "captured"]
    assert rollout.plays[0] == 3 and rollout.capture_time[1] == pytest.approx(18.36, abs=0.05)


def test_a_study_entry_whose_every_game_failed_is_shown_without_a_rate():
    from pe_mujoco.study.reports import compare as compare_plots
    entry = {**stats.capture_rate([math.nan, math.nan], failed=[True, True]), "capture_time_s": stats.mean_ci([])}
    assert entry["rate"] is None and entry["failed"] == 2
    assert compare_plots._fmt_rate(entry) == "–" and math.isnan(compare_plots._rate(entry))


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_a_diverged_world_ends_a_q_lambda_episode_without_learning_from_it():
    from pe_mujoco.core.config import QLambdaConfig
    from pe_mujoco.learn import qlambda
    result = qlambda.train(FAST, QLambdaConfig(episodes=3, max_plays=200), np.random.default_rng(0), mode="physics",
                           physics=AS_SET)
    assert result.episode_failed.all() and not result.episode_captured.any()
    assert (result.episode_plays < 200).all()            # each episode ended on the period its world failed
    assert math.isnan(result.capture_rate)               # no episode played to an outcome
    for table, visits in zip(result.q_tables, result.visits):
        assert np.isfinite(table).all()
        # one update per counted play: the failed period's transition is not learned from
        assert visits.sum() == result.episode_plays.sum()


# --- issue 26: a failure is never read as a result, in any table, sentence or exit status ------------
TINY = {"qlambda.episodes": 5, "qlambda.max_plays": 150, "stage1.iterations": 3, "stage1.population": 6, "stage1.plays": 60,
        "stage2.iterations": 2, "stage2.population": 4, "stage2.plays": 60, "reward_ga.iterations": 2,
        "reward_ga.population": 4, "reward_ga.plays": 60, "eval_plays": 150}
FAILED_GAMES = ("qlbgfc", "classical_vs_sharp_turn")       # the evaluation games made to fail below


@pytest.fixture(scope="module")
def failed_reproduce(tmp_path_factory):
    """A tiny `reproduce` (CLI) whose QLBGFC and classical-vs-sharp-turn games from the evaluation start fail."""
    import contextlib
    import io

    from pe_mujoco.study.pipeline import techniques as tech
    from pe_mujoco.study.studies import play as play_module
    out = tmp_path_factory.mktemp("failed") / "run"
    order = [*tech.NAMES, "classical_vs_sharp_turn"]             # reproduce plays them in this order
    real, calls = play_module.evaluate_pair, []

    def evaluate(config, pursuer, evader, start):
        name = order[len(calls)]
        calls.append(name)
        capture, path, failure = real(config, pursuer, evader, start)
        return (None, path, "the physics world diverged (made to fail)") if name in FAILED_GAMES else (capture, path, failure)
    stdout, stderr = io.StringIO(), io.StringIO()
    with pytest.MonkeyPatch.context() as patch, contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        patch.setattr(play_module, "evaluate_pair", evaluate)
        status = main(["reproduce", "--out", str(out), "--scale", "quick", "--no-video", "--quiet",
                       *[a for k, v in TINY.items() for a in ("--set", f"{k}={v}")]])
    assert calls == order
    return {"status": status, "stdout": stdout.getvalue(), "stderr": stderr.getvalue(), "out": out,
            "results": json.loads((out / "results.json").read_text()), "report": (out / "report.md").read_text()}


def test_reproduce_exits_non_zero_when_its_evaluations_failed(failed_reproduce):
    assert failed_reproduce["status"] == 1                       # as play does
    assert "qlbgfc FAILED (not a result)" in failed_reproduce["stdout"]
    err = failed_reproduce["stderr"].strip().splitlines()
    assert len(err) == 1 and "2 evaluation game(s) failed" in err[0], err


def test_reproduce_reads_no_capture_escape_or_gap_from_a_failed_game(failed_reproduce):
    results, report = failed_reproduce["results"], failed_reproduce["report"]
    assert results["outcome"]["qlbgfc"] == "failed" and set(results["failures"]) == set(FAILED_GAMES)
    gaps = results["path_gap_to_classical_m"]
    assert gaps["qlbgfc"] is None and all(isinstance(gaps[k], float) for k in ("qlambda", "reward_ga"))
    rows = {line.split("|")[1].strip(): line for line in report.splitlines() if line.startswith("| ")}
    assert "FAILED" in rows["classical pursuer vs sharp-turn evader"] and "escape" not in rows["classical pursuer vs sharp-turn evader"]
    assert "FAILED" in rows["QLBGFC"] and "escape" not in rows["QLBGFC"]
    closest = min(("qlambda", "reward_ga"), key=gaps.get)         # among the games that did not fail
    assert rows["path closest to the classical strategy's (Fig. 8)"].split("|")[3].strip() == \
        f"{closest} (of the 2 whose games did not fail)"
    assert "qlbgfc – (a game failed)" in report
    assert report.splitlines()[2].startswith("**Evaluation games failed**: 2 of the 5 games")    # the report leads with it


def _seed_entry(seed, names, all_failed_key):
    from pe_mujoco.study.pipeline import techniques as tech
    from pe_mujoco.study.studies import seeds
    heldout = {}
    for p in names:
        for e in names:
            key = tech.matchup_key(p, e)
            heldout[key] = (seeds.outcome([np.nan] * 4, [True] * 4) if key == all_failed_key
                            else seeds.outcome([3.0, np.nan, 2.0, 1.0], [False, False, True, False]))
    selection = {option: {k: heldout[k] for k in seeds.SELECTION_KEYS} for option in seeds.SELECT_OPTIONS}
    learned = [n for n in names if n != "classical"]
    return {"seed": seed, "capture_time_s": {n: None for n in names}, "outcome": {n: "failed" for n in names},
            "heldout": heldout,
            "path_gap_to_classical_m": {"eval_start": {n: None for n in learned}, "heldout": {n: None for n in learned}},
            "selection": {"select": {"stage1": "validation", "stage2": "validation", "reward_ga": "validation"},
                          "heldout": selection}, "learning_time_s": {}, "q": {}}


def test_a_seeds_summary_whose_every_game_of_a_matchup_failed_is_written_and_reads_no_failure():
    from pe_mujoco.study.pipeline import techniques as tech
    from pe_mujoco.study.reports.seeds import headline, summary_markdown
    from pe_mujoco.study.studies import seeds
    per_seed = [_seed_entry(s, tech.NAMES, "qlbgfc_vs_classical") for s in (0, 1)]
    summary = seeds.summarize(per_seed, {"scale": "quick", "mode": "physics"}, 60.0, starts=4)
    text = summary_markdown(summary, GameConfig())               # crashed with a TypeError
    held = [line for line in text.splitlines() if line.startswith("| 0 |")][0]
    assert "escape" not in held and held.count("FAILED") == len(tech.NAMES)
    failed_heldout = 4 * 2 + 15 * 2                              # every game of one matchup, one game of the 15 others
    assert f"{failed_heldout} of the {4 * 2 * 16} held-out games and 8 of the 8 games from (6, 7) failed" in headline(summary)[0]
    assert "8 of the 8 games over the seeds failed and are not counted" in headline(summary)[1]


def test_compare_divergence_leaves_out_the_games_that_failed(tmp_path):
    from pe_mujoco.study.pipeline import techniques as tech
    from pe_mujoco.study.studies import compare
    key = tech.controller_key("qlbgfc", "kinematic")
    path = np.zeros((6, 3, 2, 3))
    other = path.copy()
    other[..., 0] = 1.0                                          # 1 m apart (both robots) in games 0 and 2
    other[:, 1, :, 0] = 100.0                                    # game 1, which failed in the second evaluation
    plays = np.full(3, 5)
    np.savez(tmp_path / "a.npz", **{key: path, tech.plays_key(key): plays})
    np.savez(tmp_path / "b.npz", **{key: other, tech.plays_key(key): plays})
    divergence = compare.divergence_between([tmp_path / "a.npz"], [tmp_path / "b.npz"], [key], [{key: [False] * 3}],
                                            [{key: [False, True, False]}])[key]
    assert divergence["mean_m"]["mean"] == pytest.approx(1.0) and divergence["max_m"] == pytest.approx(1.0)
    assert (divergence["failed"], divergence["games"]) == (1, 3)


def test_compare_reading_says_how_many_games_failed_and_leads_with_most_failing():
    from pe_mujoco.study.pipeline import techniques as tech
    from pe_mujoco.study.reports.compare import failure_lead, reading
    from pe_mujoco.study.studies.compare import _capture_summary
    techniques = ("classical", "qlbgfc")
    times = [5.0, 6.0, 7.0] + [float("nan")] * 22                # 3 captures, 22 failed games of 25
    failed = [False] * 3 + [True] * 22
    keys = [tech.controller_key(t, "physics") for t in techniques]
    matchups = [tech.matchup_key(p, e) for p in techniques for e in techniques]
    run = {"self_play": {k: times for k in keys}, "cross_play": {k: times for k in matchups},
           "failed": {k: failed for k in keys + matchups}}
    results = {"modes": ["physics"], "techniques": list(techniques), "divergence": {},
               "summary": {"physics": {k: _capture_summary([run], "self_play", k) for k in keys}},
               "cross_play": {"physics": {k: _capture_summary([run], "cross_play", k) for k in matchups}}}
    lines = reading(results)
    assert "100% of the 3 games played to an outcome (22 of 25 failed)" in lines[0]
    assert failure_lead(results)[0].startswith("- **Most games failed**: 132 of the 150 evaluation games failed")


@pytest.mark.parametrize("outcomes, lead", [
    ((["captured", "escaped"], ["captured", "captured"]), None),
    ((["captured", "escaped"], ["failed", "captured"]), "1 of the 4 games failed"),
    ((["failed", "escaped"], ["failed", "failed"]), "**Most games failed**: 3 of the 4 games failed"),
])
def test_a_regimes_report_leads_with_its_failed_games(outcomes, lead):
    from pe_mujoco.study.reports.regimes import failure_lead
    pair = {"kinematic": {"outcomes": outcomes[0]}, "physics": {"outcomes": outcomes[1], "failed": outcomes[1].count("failed")},
            "gap": {"path_gap_m": None}}
    lines = failure_lead({"points": [{"pairs": {"classical": pair}}]})
    assert (lines == []) if lead is None else lines[0].startswith(lead)


@pytest.mark.parametrize("fused", [True, False])
def test_an_overflowing_kinematic_start_fails_on_the_compiled_path_too(fused):
    from pe_mujoco.control.policies import FuzzyPolicy
    config = GameConfig()
    params = np.concatenate([np.zeros(6), np.full(6, 0.5), np.zeros(9)])
    game = BatchedGame(config, 2, "kinematic")
    rollout = play_games(game, FuzzyPolicy(PURSUER, params, config), FuzzyPolicy(EVADER, params, config),
                         np.array([[1e154, 0.0], [6.0, 7.0]]), 50, fused=fused)
    assert rollout.outcomes()[0] == "failed" and rollout.failure_reason[0]
    assert rollout.outcomes()[1] != "failed"                     # the other game plays on


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_an_overflowing_start_given_to_the_dm_control_task_ends_as_a_failure_not_an_escape():
    from pe_mujoco import suite
    env = suite.load(mode="kinematic", evader_start=(1e154, 0.0, 0.0))     # distances overflow to inf
    env.reset()
    step = env.step([np.zeros(1), np.zeros(1)])
    assert step.last() and env.task.failed
    assert np.isfinite(step.reward).all()                                   # no NaN reward read as a result
    env.close()
