"""Genetic-algorithm operators on a population array (P, G) (section IV-C, Algorithm 2 steps c-e).

One generation: sort by fitness, keep the best `parent_fraction` as parents (they survive
unchanged), and fill the rest with children: two random parents, single-point crossover with
probability `crossover_prob` (the genes after a random cut come from the second parent),
then each gene mutated with probability `mutation_prob` by Gaussian noise of standard
deviation `mutation_scale` x the gene's range, clipped to the bounds. Fitness is never cached:
under co-evolution the same chromosome scores differently against a changed opponent.
"""
from __future__ import annotations

import numpy as np

from ..core.config import GAConfig


def initial_population(rng: np.random.Generator, low: np.ndarray, high: np.ndarray, size: int) -> np.ndarray:
    """(size, G) chromosomes uniform within the bounds."""
    return rng.uniform(low, high, size=(size, len(low)))


def rank(fitness: np.ndarray, minimize: bool) -> np.ndarray:
    """Indices from best to worst (Algorithm 2 step c); a stable sort keeps ties in order."""
    fitness = np.asarray(fitness, dtype=float)
    return np.argsort(fitness if minimize else -fitness, kind="stable")


def next_generation(rng: np.random.Generator, population: np.ndarray, fitness: np.ndarray, *, minimize: bool,
                    config: GAConfig, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Parents (sorted best first) followed by their children; same shape as `population`."""
    size, genes = population.shape
    ranked = population[rank(fitness, minimize)]
    n_parents = max(1, int(round(config.parent_fraction * size)))
    parents = ranked[:n_parents]                                          # step d
    n_children = size - n_parents
    first = parents[rng.integers(n_parents, size=n_children)]             # step e
    second = parents[rng.integers(n_parents, size=n_children)]
    crosses = rng.random(n_children) < config.crossover_prob
    cut = rng.integers(1, genes, size=n_children) if genes > 1 else np.zeros(n_children, dtype=int)
    from_second = crosses[:, None] & (np.arange(genes)[None, :] >= cut[:, None])
    children = np.where(from_second, second, first)
    mutates = rng.random((n_children, genes)) < config.mutation_prob
    noise = rng.standard_normal((n_children, genes)) * (config.mutation_scale * (high - low))
    children = np.clip(children + mutates * noise, low, high)
    return np.concatenate([parents, children], axis=0)
