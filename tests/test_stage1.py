"""QLBGFC stage 1 (Algorithm 2): the compiled MSE of eq. (20) against the equations by hand, the
compiled GA loop against the plain loop of numpy operators, seeding, and the validation choice."""
import math

import numpy as np
import pytest

from pe_mujoco.control.fuzzy import flc_from_tables, flc_on_points, membership_tables, parameter_bounds, rule_tables, tensor_axes
from pe_mujoco.control.policies import FuzzyPolicy
from pe_mujoco.control.rollout import play_games
from pe_mujoco.core.config import EVADER, PURSUER, GAConfig, GameConfig
from pe_mujoco.core.game import BatchedGame
from pe_mujoco.learn import qlbgfc
from pe_mujoco.learn.coevolution import capture_time_fitness, select_controllers, validation_starts
from pe_mujoco.learn.ga import initial_population, next_generation, rank

GRID = np.stack(np.meshgrid(np.linspace(-1, 1, 11), np.linspace(-1, 1, 11), indexing="ij"), axis=-1).reshape(-1, 2)


def hand_mse(params, points, targets, steer_limit):
    """eq. (17)-(20) written out: Gaussian MFs, product AND over the 9 rules, weighted average of
    the consequents (inputs clipped to [-1, 1], output to the steering range), then 1/(2L) sum err^2."""
    c1, c2, s1, s2, k = params[0:3], params[3:6], params[6:9], params[9:12], params[12:21]
    total = 0.0
    for (x1, x2), target in zip(points, targets):
        x1, x2 = min(max(x1, -1.0), 1.0), min(max(x2, -1.0), 1.0)
        num = den = 0.0
        for i in range(3):
            for j in range(3):
                w = math.exp(-0.5 * ((x1 - c1[i]) / s1[i]) ** 2) * math.exp(-0.5 * ((x2 - c2[j]) / s2[j]) ** 2)
                num += w * k[3 * i + j]
                den += w
        u = min(max(num / den, -steer_limit), steer_limit)
        total += (target - u) ** 2
    return total / (2 * len(points))


def numpy_mse(populations, points, targets, steer_limit):
    """eq. (20) as stage 1 first computed it: every controller at every point, then numpy's mean."""
    return 0.5 * np.mean((targets[None, :] - flc_on_points(populations, points, steer_limit)) ** 2, axis=1)


@pytest.mark.parametrize("case", ["grid", "visited subset", "off grid", "off grid, repeated values", "5 points",
                                  "64 points", "129 points", "many points"])
def test_lookup_mse_is_eq_20_by_hand_and_numpys_mean_bit_for_bit(rng, case):
    steer_limit = 0.5
    population = rng.uniform(*parameter_bounds(steer_limit), (6, 21))
    points = {"grid": GRID, "visited subset": GRID[rng.random(121) < 0.6],
              "off grid": rng.uniform(-1.3, 1.3, (300, 2)),                     # > 128 points: numpy's pairwise blocks
              "off grid, repeated values": np.round(rng.uniform(-1.2, 1.2, (40, 2)), 1),
              "5 points": GRID[:5], "64 points": GRID[:64],                    # < 8 points: no running sums; a multiple of 8
              "129 points": rng.uniform(-1, 1, (129, 2)), "many points": rng.uniform(-1, 1, (2500, 2))}[case]
    targets = rng.uniform(-steer_limit, steer_limit, len(points))
    mse = qlbgfc.lookup_mse(population, points, targets, steer_limit)
    for p in range(len(population)):
        assert mse[p] == pytest.approx(hand_mse(population[p], points, targets, steer_limit), rel=1e-12)
    np.testing.assert_array_equal(mse, numpy_mse(population, points, targets, steer_limit))


def test_rule_tables_give_flc_scalars_outputs_bit_for_bit(rng):
    population = rng.uniform(*parameter_bounds(1.0), (9, 21))
    points = np.concatenate([GRID[::3], [[2.0, -3.0], [0.05, 0.95]]])         # clipped inputs too
    values1, values2, index1, index2 = tensor_axes(points)
    assert len(values1) < len(points) and np.all(np.abs(values1) <= 1.0)
    mu1, mu2 = np.empty((3, len(values1), 9)), np.empty((3, len(values2), 9))
    membership_tables(population, values1, values2, mu1, mu2)
    weighted2, total2 = np.empty(mu2.shape), np.empty(mu2.shape[1:])
    rule_tables(population, mu2, weighted2, total2)
    expected = flc_on_points(population, points, 1.0)
    for point in range(len(points)):
        out = np.empty(9)
        flc_from_tables(mu1, weighted2, total2, index1[point], index2[point], 1.0, out)
        np.testing.assert_array_equal(out, expected[:, point])


def test_lookup_mse_checks_shapes_and_is_nan_without_points(rng):
    population = rng.uniform(*parameter_bounds(0.5), (3, 21))
    assert np.isnan(qlbgfc.lookup_mse(population, np.empty((0, 2)), np.empty(0), 0.5)).all()
    with pytest.raises(ValueError):
        qlbgfc.lookup_mse(population[:, :20], GRID, np.zeros(121), 0.5)


def plain_stage1_fit(tables, game, config, rng):
    """Algorithm 2 stage 1 as a plain loop of the numpy-level operators (every chromosome's MSE
    recomputed each generation by numpy_mse), the reference for the compiled loop."""
    populations, history = [], np.zeros((config.iterations, 2))
    for role in (PURSUER, EVADER):
        visited = np.asarray(tables[role]["visited"], dtype=bool)
        states, targets = tables[role]["states"][visited], tables[role]["action"][visited]
        limit = game.steer_limits[role]
        low, high = parameter_bounds(limit)
        population = initial_population(rng, low, high, config.population)
        for iteration in range(config.iterations):
            mse = numpy_mse(population, states, targets, limit)
            history[iteration, role] = mse.min()
            population = next_generation(rng, population, mse, minimize=True, config=config, low=low, high=high)
        populations.append(population[rank(numpy_mse(population, states, targets, limit), minimize=True)])
    return populations, history


def lookup_tables(rng, game):
    target = rng.uniform(*parameter_bounds(game.steer_limits[PURSUER]), (1, 21))
    actions = flc_on_points(target, GRID, game.steer_limits[PURSUER])[0]
    return [{"states": GRID, "action": actions, "visited": rng.random(121) < 0.8},
            {"states": GRID, "action": rng.uniform(-1, 1, 121), "visited": np.ones(121, dtype=bool)}]


@pytest.mark.parametrize("ga, case", [(GAConfig(iterations=25, population=30), "tables"),
                                      (GAConfig(iterations=12, population=15, parent_fraction=0.3, mutation_prob=0.5,
                                                crossover_prob=0.9, mutation_scale=0.3), "tables"),
                                      (GAConfig(iterations=40, population=20, mutation_prob=0.02, crossover_prob=0.05),
                                       "tables"),                               # many clones: ties with their parents
                                      (GAConfig(iterations=5, population=8, parent_fraction=1.0), "tables"),   # no children
                                      (GAConfig(iterations=6, population=12), "NaN targets")])
def test_compiled_stage1_fit_is_the_plain_ga_bit_for_bit(rng, ga, case):
    game = GameConfig()
    tables = lookup_tables(rng, game)
    if case == "NaN targets":                                                  # every MSE NaN: ranked last, in order
        tables[EVADER]["action"] = np.where(rng.random(121) < 0.1, np.nan, tables[EVADER]["action"])
    plain_rng, fast_rng = np.random.default_rng(7), np.random.default_rng(7)
    populations, history = plain_stage1_fit(tables, game, ga, plain_rng)
    fitted = qlbgfc.fit_stage1(tables, game, ga, fast_rng)
    for role in (PURSUER, EVADER):
        np.testing.assert_array_equal(fitted.populations[role], populations[role])
    np.testing.assert_array_equal(fitted.best_mse, history)
    assert fast_rng.bit_generator.state == plain_rng.bit_generator.state       # the same draws, in the same order
    assert fitted.chosen is None and fitted.validation_scores is None


def test_stage1_is_seeded():
    game, ga = GameConfig(), GAConfig(iterations=20, population=24, candidates=3, validation_starts=2, plays=100)
    tables = lookup_tables(np.random.default_rng(3), game)
    first, again = (qlbgfc.stage1(tables, game, ga, np.random.default_rng(11)) for _ in range(2))
    other = qlbgfc.stage1(tables, game, ga, np.random.default_rng(12))
    for role in (PURSUER, EVADER):
        np.testing.assert_array_equal(first.populations[role], again.populations[role])
        assert not np.array_equal(first.populations[role], other.populations[role])
    np.testing.assert_array_equal(first.best_mse, again.best_mse)
    np.testing.assert_array_equal(first.chosen, again.chosen)
    np.testing.assert_array_equal(first.validation_scores, again.validation_scores)


def test_validation_plays_each_distinct_pair_once_with_the_full_round_robins_result(rng, monkeypatch):
    from pe_mujoco.learn import coevolution
    played = []                                          # the size of each batch the selection plays

    def counted(config, batch_size, *args, **kwargs):
        played.append(batch_size)
        return BatchedGame(config, batch_size, *args, **kwargs)
    monkeypatch.setattr(coevolution, "BatchedGame", counted)
    game = GameConfig()
    ga = GAConfig(iterations=1, population=10, candidates=6, validation_starts=3, plays=200)
    pursuers = rng.uniform(*parameter_bounds(game.steer_limits[PURSUER]), (3, 21))[[0, 1, 0, 2, 1, 1, 2, 0, 0, 1]]
    evaders = rng.uniform(*parameter_bounds(game.steer_limits[EVADER]), (10, 21))
    evaders[3] = evaders[1]
    fitness = capture_time_fitness(ga.plays * game.control_period)
    chosen, scores = select_controllers([pursuers, evaders], game, ga, fitness, (True, False))
    # the first 6 pursuers hold 3 distinct rows, the first 6 evaders 5: 3 x 5 pairs from 3 starts, not 6 x 6 x 3
    assert played == [3 * 5 * 3]
    # the round robin written out: candidate i against candidate j from every start, all k * k * starts games
    k, n = 6, 3
    batch = BatchedGame(game, k * k * n)
    starts = np.tile(validation_starts(batch, n), (k * k, 1))
    rollout = play_games(batch, FuzzyPolicy(PURSUER, np.repeat(pursuers[:k], k * n, axis=0), game),
                         FuzzyPolicy(EVADER, np.tile(np.repeat(evaders[:k], n, axis=0), (k, 1)), game), starts, ga.plays)
    batch.close()
    times = [np.asarray(f).reshape(k, k, n).mean(axis=2) for f in fitness(rollout)]
    expected = np.stack([times[PURSUER].mean(axis=1), times[EVADER].mean(axis=0)])
    np.testing.assert_array_equal(scores, expected)
    assert chosen.tolist() == [int(np.argmin(expected[PURSUER])), int(np.argmax(expected[EVADER]))]
