"""The two documented ablations of phase 1: qlambda.alpha_schedule and game.reward."""
import math

import numpy as np
import pytest

from pe_mujoco import BatchedGame, GameConfig
from pe_mujoco.control.fuzzy import parameter_bounds
from pe_mujoco.control.policies import FuzzyPolicy
from pe_mujoco.control.rollout import play_games
from pe_mujoco.core.config import ConfigError, QLambdaConfig, RunConfig, preset, with_overrides
from pe_mujoco.learn import qlambda


def test_defaults_are_the_papers():
    assert GameConfig().reward == "paper"
    assert QLambdaConfig().alpha_schedule == "episode"


@pytest.mark.parametrize("make, message", [
    (lambda: QLambdaConfig(alpha_schedule="step"), "qlambda.alpha_schedule must be one of ['episode', 'play'], got 'step'"),
    (lambda: GameConfig(reward="shaped"), "game.reward must be one of ['paper', 'difference'], got 'shaped'"),
    (lambda: with_overrides(preset("quick"), {"qlambda.alpha_schedule": 1}), "qlambda.alpha_schedule must be one of"),
])
def test_an_unknown_option_is_refused_naming_the_parameter(make, message):
    with pytest.raises(ConfigError, match=message.replace("[", r"\[").replace("]", r"\]").replace(".", r"\.")):
        make()


def test_both_options_are_saved_in_the_run_configuration_and_read_back():
    config = with_overrides(preset("quick"), {"qlambda.alpha_schedule": "play", "game.reward": "difference"})
    saved = config.to_dict()
    assert saved["qlambda"]["alpha_schedule"] == "play" and saved["game"]["reward"] == "difference"
    assert RunConfig.from_dict(saved) == config


def straight_line_eq8(evader_start, evader_heading, plays, config):
    """eq. (8) per period for both cars driving straight (steering 0), from their positions by hand:
    the pursuer from (0, 0) along +x at V_p, the evader from evader_start along its heading at V_e."""
    t = config.control_period * np.arange(plays + 1)
    pursuer = np.stack([config.pursuer_speed * t, 0 * t], axis=1)
    evader = np.asarray(evader_start) + config.evader_speed * t[:, None] * [math.cos(evader_heading), math.sin(evader_heading)]
    distance = np.hypot(*(evader - pursuer).T)
    return (distance[:-1] - distance[1:]) / ((config.pursuer_speed + config.evader_speed) * config.control_period)


@pytest.mark.parametrize("heading", [0.0, math.pi / 2, 2.5])
def test_the_difference_reward_by_hand_on_straight_lines_and_zero_sum(heading):
    plays = 40
    paper = straight_line_eq8((3.0, 4.0), heading, plays, GameConfig())
    expected = np.diff(paper, prepend=0.0)                          # r'_{t+1} = r_{t+1} - r_t, r_0 = 0
    assert np.ptp(paper) > 1e-3                                     # the eq. (8) value changes along the way
    for reward, want in (("paper", paper), ("difference", expected)):
        game = BatchedGame(GameConfig(reward=reward), 1)
        game.reset(np.array([[3.0, 4.0, heading]]), max_plays=plays)
        got = np.array([game.step([0.0], [0.0]).reward[0] for _ in range(plays)])
        np.testing.assert_allclose(got[:, 0], want, rtol=0, atol=1e-12, err_msg=reward)
        np.testing.assert_array_equal(got[:, 1], -got[:, 0])       # zero-sum
        assert not game.captured[0]
    # over a game the differences telescope to the last period's eq. (8) value
    assert expected.sum() == pytest.approx(paper[-1], abs=1e-12)


def test_the_difference_reward_restarts_from_zero_at_every_reset():
    game = BatchedGame(GameConfig(reward="difference"), 1)
    first = []
    for _ in range(2):
        game.reset(np.array([[3.0, 4.0, 0.0]]), max_plays=5)
        first.append([game.step([0.0], [0.0]).reward[0, 0] for _ in range(5)])
    assert first[0] == first[1]
    assert first[0][0] == pytest.approx(straight_line_eq8((3.0, 4.0), 0.0, 1, GameConfig())[0], abs=1e-12)


def test_the_difference_reward_at_a_capture_uses_the_capture_radius():
    # head on along the x axis from D = 1.05: D falls by (V_p + V_e) T = 0.15 per period (eq. 8 = 1)
    # to 0.15, then reaches the capture radius 0.1 a third of the way into the 7th period, where D
    # is taken as 0.1 (eq. 8 = 1/3): the differences are 1, 0, 0, 0, 0, 0, -2/3
    config = GameConfig(reward="difference")
    game = BatchedGame(config, 1)
    game.reset(np.array([[1.05, 0.0, math.pi]]), max_plays=20)
    rewards = []
    while not game.done[0]:
        rewards.append(game.step([0.0], [0.0]).reward[0, 0])
    np.testing.assert_allclose(rewards, [1, 0, 0, 0, 0, 0, -2 / 3], rtol=0, atol=1e-9)
    assert game.captured[0] and game.capture_time[0] == pytest.approx((6 + 1 / 3) * 0.1)


@pytest.mark.parametrize("reward", GameConfig.REWARDS)
def test_fused_fuzzy_rollout_and_plain_game_agree_bit_for_bit(rng, reward):
    config = GameConfig(reward=reward)
    policies = [FuzzyPolicy(role, rng.uniform(*parameter_bounds(limit), (30, 21)), config)
                for role, limit in enumerate(config.steer_limits)]
    game = BatchedGame(config, 30)
    starts = game.random_evader_starts(rng) * 0.4
    fused = play_games(game, *policies, starts, 300, fused=True)
    plain = play_games(game, *policies, starts, 300, fused=False)
    assert fused.captured.any() and not fused.captured.all()
    for field in ("capture_time", "reward_sum", "plays"):
        np.testing.assert_array_equal(getattr(fused, field), getattr(plain, field), err_msg=field)


@pytest.mark.parametrize("schedule", QLambdaConfig.ALPHA_SCHEDULES)
def test_alpha_is_one_over_the_episode_or_one_over_the_play_count_overall(monkeypatch, schedule):
    # the plain driver's learning rates, recorded at every update, against 1/i (eq. 21) or 1/t
    seen = []
    learn = qlambda.TabularAgent.learn

    def spy(self, state, action, reward, next_state, terminal, alpha, config):
        seen.append(alpha)
        return learn(self, state, action, reward, next_state, terminal, alpha, config)

    monkeypatch.setattr(qlambda.TabularAgent, "learn", spy)
    config = QLambdaConfig(episodes=4, max_plays=30, alpha_schedule=schedule)
    result = qlambda.train(GameConfig(), config, np.random.default_rng(5), fused=False)
    plays = result.episode_plays
    assert plays.sum() > 30 and np.all(plays > 0)
    if schedule == "episode":
        expected = np.concatenate([np.full(n, 1.0 / (i + 1)) for i, n in enumerate(plays)])
    else:
        expected = 1.0 / np.arange(1, plays.sum() + 1)
    np.testing.assert_array_equal(np.asarray(seen), np.repeat(expected, 2))    # the same for both robots


def test_each_option_changes_what_is_learned():
    base = qlambda.train(GameConfig(), QLambdaConfig(episodes=6, max_plays=200), np.random.default_rng(1))
    play = qlambda.train(GameConfig(), QLambdaConfig(episodes=6, max_plays=200, alpha_schedule="play"),
                         np.random.default_rng(1))
    difference = qlambda.train(GameConfig(reward="difference"), QLambdaConfig(episodes=6, max_plays=200),
                               np.random.default_rng(1))
    for other in (play, difference):
        for role in (0, 1):
            assert not np.array_equal(base.q_tables[role], other.q_tables[role])


def test_the_curve_shape_of_a_rise_that_levels_off_and_of_an_early_peak():
    from pe_mujoco.study.metrics import q_curve_shape
    rise = np.concatenate([np.linspace(0.0, 10.0, 11)[1:], np.full(20, 10.0)])    # 1 ... 10, then flat
    shape = q_curve_shape(rise)
    assert shape["rising_share"] == 1.0 and shape["peak_over_final"] == 1.0
    assert shape["levels_off_episode"] == 10                   # 9.5 (episode 10) onward is within 5% of 10
    peak = q_curve_shape(np.array([5.0, 20.0, 12.0, 10.0, 10.0, 10.0]))
    assert peak["peak_over_final"] == 2.0 and peak["levels_off_episode"] == 4
    assert peak["rising_share"] == pytest.approx(3 / 5)         # flat steps count as not falling


def test_n_eff_is_the_final_l1_norm_over_the_largest_value_over_training():
    from pe_mujoco.study.metrics import q_statistics
    q_norm = np.array([[4.0, 1.0], [30.0, 6.0]])
    q_min = np.array([[-3.0, -0.5], [-1.0, -0.2]])
    q_max = np.array([[1.0, 0.1], [2.0, 0.3]])
    stats = q_statistics(q_norm, q_min, q_max)
    assert stats["pursuer"]["n_eff"] == 10.0 and stats["pursuer"]["n_eff_final"] == 15.0
    assert stats["evader"]["n_eff"] == 12.0 and stats["evader"]["n_eff_final"] == 20.0
    assert stats["pursuer"]["q_range"] == [-3.0, 2.0] and stats["pursuer"]["q_range_final"] == [-1.0, 2.0]


def test_the_report_names_this_runs_reading_and_the_measured_comparison():
    from pe_mujoco.study.reports import reproduce as report
    text = "\n".join(report.q_ablation_lines(preset("paper")))
    assert "This run's reading: **episode/paper** (the paper's, the default)" in text
    for alpha_schedule, reward in report.Q_READINGS:
        assert f"| {alpha_schedule}/{reward} |" in text
    assert report.Q_ABLATIONS_COMMAND in text
    # the documented verdict is the one its figures give
    assert f"**{report.closest_reading(report.measured_q_ablations()['aggregate'])}** comes closest" in text
    played = "\n".join(report.q_ablation_lines(with_overrides(preset("paper"), {"game.reward": "difference"})))
    assert "This run's reading: **episode/difference** (an ablation" in played


def test_the_measured_comparison_is_package_data_in_the_digests_form():
    """report.md's four readings come from q_ablations.json beside the module (shipped by
    pyproject's package-data), in the form experiments/q_ablations.py writes as digest.json."""
    from pathlib import Path

    from pe_mujoco.study.reports import reproduce as report
    tomllib = pytest.importorskip("tomllib")              # Python 3.11+
    data = report.measured_q_ablations()
    assert (Path(report.__file__).parent / report.Q_ABLATIONS_FILE).is_file()
    assert set(data["aggregate"]) == {report.reading_name(*r) for r in report.Q_READINGS}
    assert data["command"] == report.Q_ABLATIONS_COMMAND and data["seeds"] == [0, 1, 2, 3, 4]
    assert report.q_ablation_digest(data) == data         # already 4 significant digits: the digest of itself
    pyproject = tomllib.loads((Path(report.__file__).parents[3] / "pyproject.toml").read_text())
    assert report.Q_ABLATIONS_FILE in pyproject["tool"]["setuptools"]["package-data"]["pe_mujoco.study.reports"]
