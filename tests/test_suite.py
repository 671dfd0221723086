"""The dm_control chase task: dm_env's conformance tests and the checks of dm_control's suite_test."""
import unittest

import dm_env
import numpy as np
import pytest
from dm_env import test_utils

from pe_mujoco import suite


class KinematicChaseTest(test_utils.EnvironmentTestMixin, unittest.TestCase):
    mode = "kinematic"
    episode_steps = 30                       # time_limit 3 s at T = 0.1 s

    def make_object_under_test(self):
        # evader far ahead and both driving straight (the spec's default action): no capture, so only
        # the time limit can end an episode
        return suite.load(mode=self.mode, random=0, evader_start=(6.0, 7.0, 0.0), time_limit=3.0)

    def make_action_sequence(self):
        """Two and a half episodes: the time limit is reached twice, each followed by an automatic reset."""
        for _ in range(2 * self.episode_steps + 15):
            yield self.make_action()

    def test_longer_action_sequence(self):
        steps = []
        check_step = self.step_environment

        def step_and_record(action=None):
            steps.append(check_step(action))
            return steps[-1]

        self.step_environment = step_and_record
        super().test_longer_action_sequence()           # dm_env's own checks of the FIRST/MID/LAST order
        n, per_pass = self.episode_steps, 2 * self.episode_steps + 15
        expected_last = [offset + i for offset in (0, per_pass) for i in (n - 1, 2 * n)]
        assert [i for i, step in enumerate(steps) if step.last()] == expected_last
        for i in expected_last:
            assert steps[i].step_type is dm_env.StepType.LAST and steps[i].discount == 1.0     # truncation, not capture
            assert steps[i + 1].step_type is dm_env.StepType.FIRST
        assert all(step.discount == 1.0 for step in steps if step.mid())


class PhysicsChaseTest(KinematicChaseTest):
    mode = "physics"


MODES = ["kinematic", "physics"]


def classical(observation):
    return [np.clip(observation[0]["delta"], -0.5, 0.5), np.clip(observation[1]["delta"], -1.0, 1.0)]


@pytest.mark.parametrize("mode", MODES)
def test_specs_are_two_agents_in_pursuer_evader_order(mode):
    env = suite.load(mode=mode, random=1)
    actions, observations, rewards = env.action_spec(), env.observation_spec(), env.reward_spec()
    assert [a.name for a in actions] == ["pursuer_steering", "evader_steering"]
    assert [a.shape for a in actions] == [(1,), (1,)]
    assert (float(actions[0].minimum), float(actions[0].maximum), float(actions[1].maximum)) == (-0.5, 0.5, 1.0)
    assert len(observations) == 2 and len(rewards) == 2
    assert set(observations[0]) >= {"delta", "delta_rate", "distance", "pose", "opponent_position"}
    env.close()


@pytest.mark.parametrize("mode", MODES)
def test_observations_are_finite_match_the_spec_and_are_fresh_arrays(mode):
    env = suite.load(mode=mode, random=2, evader_start=(6.0, 7.0, 0.0))
    step = env.reset()
    previous = step.observation
    for _ in range(30):
        step = env.step(classical(step.observation))
        for agent, spec in zip(step.observation, env.observation_spec()):
            for key, value in agent.items():
                spec[key].validate(value)
                assert np.isfinite(value).all()
        for new, old in zip(step.observation, previous):
            for key in new:
                assert not np.shares_memory(new[key], old[key])
        assert step.reward[0] == -step.reward[1] and abs(step.reward[0]) <= 1.0
        previous = step.observation
    np.testing.assert_allclose(step.observation[0]["opponent_position"], step.observation[1]["pose"][:2])
    env.close()


@pytest.mark.parametrize("mode", MODES)
def test_capture_ends_with_discount_zero_and_the_time_limit_with_discount_one(mode):
    env = suite.load(mode=mode, evader_start=(6.0, 7.0, 0.0), time_limit=60.0)
    step = env.reset()
    steps = 0
    while not step.last():
        step = env.step(classical(step.observation))
        steps += 1
    assert step.discount == 0.0 and 180 <= steps <= 195          # ~18.4 s at T = 0.1 s
    assert env.physics.distance() <= 0.2
    env.close()
    env = suite.load(mode=mode, evader_start=(6.0, 7.0, 0.0), time_limit=1.0)
    step = env.reset()
    while not step.last():
        step = env.step(classical(step.observation))
    assert step.discount == 1.0
    env.close()


@pytest.mark.parametrize("mode", MODES)
def test_same_seed_same_trajectory_and_two_resets_start_differently(mode):
    def run(seed):
        env = suite.load(mode=mode, random=seed)
        starts = [env.reset().observation[0]["opponent_position"].copy()]
        step = env.reset()
        starts.append(step.observation[0]["opponent_position"].copy())
        poses = []
        for _ in range(20):
            step = env.step(classical(step.observation))
            poses.append(step.observation[0]["pose"].copy())
        env.close()
        return starts, np.array(poses)
    starts_a, poses_a = run(7)
    starts_b, poses_b = run(7)
    np.testing.assert_array_equal(poses_a, poses_b)
    np.testing.assert_array_equal(starts_a[0], starts_b[0])
    assert not np.allclose(starts_a[0], starts_a[1])


@pytest.mark.parametrize("mode", MODES)
def test_the_scene_follows_the_game_and_wheels_show_the_steering(mode):
    env = suite.load(mode=mode, evader_start=(3.0, 4.0, 0.0))
    step = env.reset()
    for _ in range(15):
        step = env.step([np.array([0.4]), np.array([-0.8])])
    np.testing.assert_allclose(env.physics.car_pose("pursuer"), step.observation[0]["pose"], atol=1e-6)
    left, right = env.physics.steering_angles("pursuer")
    assert left > right > 0.3                     # inner (left) wheel turns more: Ackermann
    env.close()


@pytest.mark.parametrize("bad, message", [
    ([np.array([np.nan]), np.array([0.0])], "finite"),
    ([np.zeros(2), np.array([0.0])], "shape"),
    (np.zeros(2), "list of two"),
])
def test_bad_actions_raise_a_clear_error(bad, message):
    env = suite.load(random=0)
    env.reset()
    with pytest.raises(ValueError, match=message):
        env.step(bad)
    env.close()


def test_unknown_mode_and_task_are_refused():
    from pe_mujoco import ConfigError
    with pytest.raises(ConfigError, match="mode"):
        suite.load(mode="ideal")
    with pytest.raises(ValueError, match="task"):
        suite.load(task="tag")


def test_first_step_is_first_and_has_no_reward():
    env = suite.load(random=3)
    step = env.reset()
    assert step.step_type == dm_env.StepType.FIRST and step.reward is None
    env.close()
