"""Genetic-algorithm operators on a population array (P, G) (section IV-C, Algorithm 2 steps c-e).

One generation: sort by fitness, keep the best `parent_fraction` as parents (they survive
unchanged), and fill the rest with children: two random parents, single-point crossover with
probability `crossover_prob` (the genes after a random cut come from the second parent),
then each gene mutated with probability `mutation_prob` by Gaussian noise of standard
deviation `mutation_scale` x the gene's range, clipped to the bounds. Fitness is never cached:
under co-evolution the same chromosome scores differently against a changed opponent.

The children are bred by :func:`breed`: numpy's Generator draws, in the order and shapes of the
plain numpy operators (so a seed gives the same children, bit for bit, and leaves the Generator in
the same state), then one compiled kernel crosses, mutates and clips. (The draws stay in numpy:
numba's own Generator methods would give the same numbers but take seconds to compile on a
fresh install.) Stage 1 of QLBGFC makes the same draws in its own loop (into buffers reused
across generations) and calls :func:`_breed` from its per-generation kernel.
"""
from __future__ import annotations

import numpy as np
from numba import njit

from ..core.config import GAConfig


def initial_population(rng: np.random.Generator, low: np.ndarray, high: np.ndarray, size: int) -> np.ndarray:
    """(size, G) chromosomes uniform within the bounds."""
    return rng.uniform(low, high, size=(size, len(low)))


def rank(fitness: np.ndarray, minimize: bool) -> np.ndarray:
    """Indices from best to worst (Algorithm 2 step c); a stable sort keeps ties in order."""
    fitness = np.asarray(fitness, dtype=float)
    return np.argsort(fitness if minimize else -fitness, kind="stable")


def parent_count(config: GAConfig, size: int) -> int:
    """How many of the sorted population survive as parents (step d)."""
    return max(1, int(round(config.parent_fraction * size)))


def breed(rng: np.random.Generator, parents: np.ndarray, n_children: int, crossover_prob: float, mutation_prob: float,
          step: np.ndarray, low: np.ndarray, high: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Step e: (children (n_children, G), first, second), the children of `parents` (n_parents, G)
    and the rows of their two parents. The draws are numpy's
    `rng.integers(n_parents, size=n)` (first parent), the same (second parent),
    `rng.random(n) < crossover_prob` (crosses), `rng.integers(1, G, size=n)` (cut),
    `rng.random((n, G)) < mutation_prob` (mutates) and `rng.standard_normal((n, G)) * step` (noise),
    in that order; then child = clip(crossed + mutates * noise, low, high), by :func:`_breed`."""
    n_parents, genes = parents.shape
    first = rng.integers(n_parents, size=n_children)
    second = rng.integers(n_parents, size=n_children)
    crosses = rng.random(n_children)
    cut = rng.integers(1, genes, size=n_children) if genes > 1 else np.zeros(n_children, dtype=np.int64)
    mutates = rng.random((n_children, genes))
    noise = rng.standard_normal((n_children, genes))
    children = np.empty((n_children, genes))
    _breed(np.ascontiguousarray(parents, dtype=float), first.astype(np.int64, copy=False), second.astype(np.int64, copy=False),
           crosses, cut.astype(np.int64, copy=False), mutates, noise, float(crossover_prob), float(mutation_prob),
           np.ascontiguousarray(step, dtype=float), np.ascontiguousarray(low, dtype=float),
           np.ascontiguousarray(high, dtype=float), children)
    return children, first, second


@njit(cache=True)
def _breed(parents, first, second, crosses, cut, mutates, noise, crossover_prob, mutation_prob, step, low, high, children):
    """The children (n, G) from breed's draws: single-point crossover, Gaussian mutation, clipping."""
    for c in range(children.shape[0]):
        crossed = crosses[c] < crossover_prob
        for g in range(children.shape[1]):
            gene = parents[second[c], g] if crossed and g >= cut[c] else parents[first[c], g]   # single-point crossover
            mutated = 1.0 if mutates[c, g] < mutation_prob else 0.0
            gene = gene + mutated * (noise[c, g] * step[g])                                    # Gaussian mutation
            children[c, g] = min(max(gene, low[g]), high[g])


def next_generation(rng: np.random.Generator, population: np.ndarray, fitness: np.ndarray, *, minimize: bool,
                    config: GAConfig, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """Parents (sorted best first) followed by their children; same shape as `population`."""
    size = population.shape[0]
    ranked = population[rank(fitness, minimize)]                          # step c
    parents = np.ascontiguousarray(ranked[:parent_count(config, size)])    # step d
    step = config.mutation_scale * (np.asarray(high, dtype=float) - np.asarray(low, dtype=float))
    children, _, _ = breed(rng, parents, size - parents.shape[0], config.crossover_prob, config.mutation_prob,   # step e
                           step, np.asarray(low, dtype=float), np.asarray(high, dtype=float))
    return np.concatenate([parents, children], axis=0)
