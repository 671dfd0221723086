"""A failure is an outcome of its own: a diverged or invalid world is never a capture or an escape."""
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
@pytest.mark.parametrize("mode", ["physics", "non-finite poses"])
def test_a_diverged_world_is_failed_not_captured_nor_escaped(mode):
    config = FAST if mode == "physics" else GameConfig()
    simulator = None if mode == "physics" else NaNAfter(2, periods=3)
    game = BatchedGame(config, 2, "physics" if mode == "physics" else "kinematic", AS_SET, simulator=simulator)
    try:
        rollout = play_games(game, *_classical(config), np.array([[6.0, 7.0], [3.0, -4.0]]), 40)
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
    env = suite.load(mode="physics", evader_start=(6.0, 7.0, 0.0), pursuer_speed=1000.0)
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
