"""The TSK controller against eq. (24) by hand; the GA on a function with a known minimum."""
import math

import numpy as np
import pytest

from pe_mujoco.control.fuzzy import decision_table, flc_on_points, flc_output, parameter_bounds
from pe_mujoco.core.config import GAConfig
from pe_mujoco.learn.ga import initial_population, next_generation


def hand_eq_24(params, x1, x2):
    c1, c2, s1, s2, k = params[0:3], params[3:6], params[6:9], params[9:12], params[12:21]
    mu = lambda x, c, s: math.exp(-0.5 * ((x - c) / s) ** 2)       # noqa: E731  eq. (17)
    num = den = 0.0
    for i in range(3):
        for j in range(3):
            w = mu(x1, c1[i], s1[i]) * mu(x2, c2[j], s2[j])
            num += w * k[3 * i + j]
            den += w
    return num / den


def test_flc_output_equals_eq_24_by_hand():
    params = np.array([-0.7, 0.1, 0.8, -0.5, 0.0, 0.6, 0.3, 0.4, 0.5, 0.6, 0.2, 0.35,
                       -0.4, -0.2, 0.1, -0.1, 0.0, 0.2, 0.15, 0.3, 0.45])
    for x1, x2 in [(0.2, -0.3), (-0.9, 0.7), (0.0, 0.0)]:
        assert flc_output(params, np.array([[x1, x2]]), 0.5)[0] == pytest.approx(hand_eq_24(params, x1, x2), rel=1e-12)
    # two rules' worth by hand: all MFs equal -> plain mean of K
    flat = np.concatenate([np.zeros(6), np.ones(6), np.arange(9) / 20.0])
    assert flc_output(flat, np.array([[0.3, -0.2]]), 1.0)[0] == pytest.approx(np.mean(np.arange(9) / 20.0))


def test_flc_inputs_are_clipped_and_output_clipped_to_the_steering_range():
    params = np.concatenate([np.zeros(6), np.ones(6), np.full(9, 0.9)])
    assert flc_output(params, np.array([[5.0, 0.0]]), 0.5)[0] == 0.5
    wide = np.array([-0.7, 0.1, 0.8, -0.5, 0.0, 0.6, 0.3, 0.4, 0.5, 0.6, 0.2, 0.35] + list(np.linspace(-0.5, 0.5, 9)))
    np.testing.assert_allclose(flc_output(wide, np.array([[3.0, -7.0]]), 0.5), flc_output(wide, np.array([[1.0, -1.0]]), 0.5))


def test_population_calls_agree_with_single_controllers(rng):
    low, high = parameter_bounds(1.0)
    population = rng.uniform(low, high, (7, 21))
    points = rng.uniform(-1, 1, (5, 2))
    grid = flc_on_points(population, points, 1.0)
    for p in range(7):
        for point in range(5):
            assert grid[p, point] == pytest.approx(hand_eq_24(population[p], *points[point]), rel=1e-10)
    per_game = flc_output(population, points[np.arange(7) % 5], 1.0)
    np.testing.assert_allclose(per_game, grid[np.arange(7), np.arange(7) % 5])


def test_decision_table_orders_mfs_by_centre():
    params = np.array([0.8, -0.7, 0.1, 0.6, -0.5, 0.0] + [0.3] * 6 + list(range(9)), dtype=float)
    table = decision_table(params)
    assert table["delta_centers"] == [-0.7, 0.1, 0.8]
    assert table["delta_rate_centers"] == [-0.5, 0.0, 0.6]
    # row N of delta is original MF 1, column N of delta_rate is original MF 1 -> K[3*1+1] = 4
    assert table["K"][0][0] == 4.0 and table["K"][2][2] == 0.0


def test_ga_finds_the_minimum_of_a_shifted_sphere(rng):
    config = GAConfig(iterations=300, population=60, crossover_prob=0.2, mutation_prob=0.1, mutation_scale=0.05)
    low, high = np.full(5, -1.0), np.full(5, 1.0)
    target = np.array([0.3, -0.6, 0.1, 0.8, -0.2])
    population = initial_population(rng, low, high, config.population)
    for _ in range(config.iterations):
        fitness = ((population - target) ** 2).sum(axis=1)
        population = next_generation(rng, population, fitness, minimize=True, config=config, low=low, high=high)
    best = population[0]
    assert ((best - target) ** 2).sum() < 1e-3


def test_ga_keeps_parents_best_first_and_respects_bounds(rng):
    config = GAConfig(iterations=1, population=10, parent_fraction=0.3, mutation_prob=1.0, mutation_scale=5.0)
    low, high = np.zeros(4), np.ones(4)
    population = rng.uniform(low, high, (10, 4))
    fitness = rng.random(10)
    new = next_generation(rng, population, fitness, minimize=False, config=config, low=low, high=high)
    np.testing.assert_array_equal(new[:3], population[np.argsort(-fitness)[:3]])
    assert new.shape == population.shape and np.all((new >= low) & (new <= high))


def numpy_next_generation(rng, population, fitness, *, minimize, config, low, high):
    """One generation by numpy's operators, as next_generation is documented (the reference for its
    compiled children)."""
    size, genes = population.shape
    parents = population[np.argsort(fitness if minimize else -fitness, kind="stable")][:max(1, int(round(config.parent_fraction * size)))]
    n_parents, n_children = len(parents), size - len(parents)
    first = parents[rng.integers(n_parents, size=n_children)]
    second = parents[rng.integers(n_parents, size=n_children)]
    crosses = rng.random(n_children) < config.crossover_prob
    cut = rng.integers(1, genes, size=n_children) if genes > 1 else np.zeros(n_children, dtype=int)
    children = np.where(crosses[:, None] & (np.arange(genes)[None, :] >= cut[:, None]), second, first)
    mutates = rng.random((n_children, genes)) < config.mutation_prob
    noise = rng.standard_normal((n_children, genes)) * (config.mutation_scale * (high - low))
    return np.concatenate([parents, np.clip(children + mutates * noise, low, high)])


@pytest.mark.parametrize("config, genes", [(GAConfig(iterations=1, population=200), 21),
                                           (GAConfig(iterations=1, population=9, parent_fraction=0.3, mutation_prob=1.0,
                                                     crossover_prob=1.0, mutation_scale=5.0), 4),
                                           (GAConfig(iterations=1, population=5), 1),
                                           (GAConfig(iterations=1, population=4, parent_fraction=1.0), 3)])
def test_next_generation_draws_and_breeds_as_numpys_operators(config, genes):
    for seed in range(5):
        setup = np.random.default_rng(seed)
        low, high = -np.arange(1.0, genes + 1), np.arange(1.0, genes + 1)
        population = setup.uniform(low, high, (config.population, genes))
        fitness = setup.random(config.population)
        fitness[::3] = fitness[0]                                  # ties: the stable sort keeps their order
        for minimize in (True, False):
            compiled, reference = np.random.default_rng(seed + 50), np.random.default_rng(seed + 50)
            new = next_generation(compiled, population, fitness, minimize=minimize, config=config, low=low, high=high)
            expected = numpy_next_generation(reference, population, fitness, minimize=minimize, config=config, low=low, high=high)
            np.testing.assert_array_equal(new, expected)
            assert compiled.bit_generator.state == reference.bit_generator.state
