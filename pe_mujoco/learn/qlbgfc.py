"""Phase 2 of QLBGFC (Algorithm 2): a GA fits each robot's fuzzy controller to its Q(lambda)
lookup table (stage 1, MSE of eq. 20), then a GA fine-tunes both controllers in closed-loop
games with the capture time as fitness (stage 2). Phase 1 is :mod:`pe_mujoco.learn.qlambda`; the
whole pipeline (phase 1, stage 1, stage 2, timed and checkpointed) is run by
:func:`pe_mujoco.study.pipeline.driver.train`."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from ..control.fuzzy import N_MFS, N_PARAMS, flc_from_tables, membership, membership_tables, parameter_bounds, rule_tables, tensor_axes
from ..core.config import EVADER, PURSUER, GAConfig, GameConfig, PhysicsConfig
from ..core.progress import progress_bar
from .coevolution import CoevolutionResult, capture_time_fitness, coevolve, population_game, select_controllers, with_selection
from .ga import _breed, initial_population, parent_count


@dataclass
class Stage1Result:
    populations: list[np.ndarray]     # [pursuer, evader] (P, 21), sorted by final MSE, best first
    best_mse: np.ndarray              # (iterations, 2)
    chosen: np.ndarray | None = None  # (2,) the reported row of each population (None: row 0, the least MSE)
    validation_scores: np.ndarray | None = None   # (2, candidates) mean validation capture time (s)

    @property
    def best(self) -> list[np.ndarray]:
        """The reported [pursuer, evader] controllers: stage1.select = "last" keeps the least MSE,
        "validation" the best closed-loop candidate among the least-MSE ones (see GAConfig)."""
        chosen = self.chosen if self.chosen is not None else (0, 0)
        return [self.populations[PURSUER][int(chosen[PURSUER])], self.populations[EVADER][int(chosen[EVADER])]]


@njit(cache=True)
def _mse_from_tables(params, mu1, mu2, index1, index2, targets, steer_limit, out):
    """eq. (20) for every row of params (P, 21), whose MFs on the input values are mu1 (3, n1, P) and
    mu2 (3, n2, P) (membership_tables), on the points (values1[index1], values2[index2]) -> out (P,).

    Each controller's squared errors are summed as numpy's pairwise add.reduce of float64 sums them,
    so the MSE equals np.mean's bit for bit: a block of n <= 128 points is summed by eight running
    sums (points j, j + 8, ...; for n >= 8) combined pairwise, then its last n % 8 points in order;
    more points split as sum(start, n) = sum(start, h) + sum(start + h, n - h), h = n // 2 rounded
    down to a multiple of 8, unrolled on a stack (numba's disk cache cannot reload a recursive
    kernel). The squares go straight into those sums, point by point (no table of squares). (Element
    loops only: array assignments and copies cost a second or more to compile.)"""
    n_controllers, n_points = params.shape[0], targets.shape[0]
    weighted2 = np.empty(mu2.shape)
    total2 = np.empty(mu2.shape[1:])
    rule_tables(params, mu2, weighted2, total2)
    levels, size = 1, n_points                  # the deepest stack of pending sums: the right halves' chain
    while size > 128:
        size -= size // 2 - (size // 2) % 8
        levels += 1
    sums = np.empty((levels, n_controllers))
    running = np.empty((8, n_controllers))
    flc = np.empty(n_controllers)
    task_start = np.empty(2 * levels + 1, dtype=np.int64)   # a task: sum a range of points, or (size -1) add the top two sums
    task_size = np.empty(2 * levels + 1, dtype=np.int64)
    tasks, depth = 1, 0
    task_start[0], task_size[0] = 0, n_points
    while tasks > 0:
        tasks -= 1
        start, size = task_start[tasks], task_size[tasks]
        if size < 0:
            depth -= 1
            for p in range(n_controllers):
                sums[depth - 1, p] += sums[depth, p]          # left + right
        elif size <= 128:
            main = size - size % 8 if size >= 8 else 0        # the points of the eight running sums
            for j in range(8):
                for p in range(n_controllers):
                    running[j, p] = 0.0                       # 0 + the first square: that square
            for point in range(start, start + main):
                flc_from_tables(mu1, weighted2, total2, index1[point], index2[point], steer_limit, flc)   # eq. (24)
                for p in range(n_controllers):
                    error = targets[point] - flc[p]
                    running[(point - start) % 8, p] += error * error                      # (u_d - u_flc)^2
            for p in range(n_controllers):
                sums[depth, p] = 0.0 if main == 0 else ((running[0, p] + running[1, p]) + (running[2, p] + running[3, p])) \
                    + ((running[4, p] + running[5, p]) + (running[6, p] + running[7, p]))
            for point in range(start + main, start + size):
                flc_from_tables(mu1, weighted2, total2, index1[point], index2[point], steer_limit, flc)
                for p in range(n_controllers):
                    error = targets[point] - flc[p]
                    sums[depth, p] += error * error
            depth += 1
        else:
            half = size // 2
            half -= half % 8
            task_size[tasks] = -1                  # after both halves: their sum
            task_start[tasks + 1], task_size[tasks + 1] = start + half, size - half
            task_start[tasks + 2], task_size[tasks + 2] = start, half        # the left half first
            tasks += 3
    for p in range(n_controllers):
        out[p] = 0.5 * (sums[0, p] / n_points)                                    # eq. (20)


@njit(cache=True)
def _lookup_mse(params, values1, values2, index1, index2, targets, steer_limit, out):
    """eq. (20) for every row of params (P, 21) on the points (values1[index1], values2[index2]) -> out (P,)."""
    mu1 = np.empty((N_MFS, values1.shape[0], params.shape[0]))
    mu2 = np.empty((N_MFS, values2.shape[0], params.shape[0]))
    membership_tables(params, values1, values2, mu1, mu2)                          # eq. (17) on each input's values
    _mse_from_tables(params, mu1, mu2, index1, index2, targets, steer_limit, out)


def lookup_mse(populations: np.ndarray, states: np.ndarray, targets: np.ndarray, steer_limit: float) -> np.ndarray:
    """eq. (20): MSE = 1/(2L) sum_l (u_d^l - u_flc^l)^2 for each chromosome of populations (P, 21);
    equal, bit for bit, to 0.5 * mean((targets - flc_on_points(populations, states)) ** 2, axis=1)."""
    populations = np.ascontiguousarray(populations, dtype=float)
    states, targets = np.asarray(states, dtype=float), np.ascontiguousarray(targets, dtype=float)
    if populations.ndim != 2 or populations.shape[1] != N_PARAMS or states.ndim != 2 or states.shape[1] != 2 \
            or targets.shape != states.shape[:1]:
        raise ValueError(f"populations must be (P, {N_PARAMS}), states (L, 2) and targets (L,), got "
                         f"{populations.shape}, {states.shape} and {targets.shape}")
    if targets.shape[0] == 0:
        return np.full(populations.shape[0], np.nan)                             # the mean of no points, as np.mean
    out = np.empty(populations.shape[0])
    _lookup_mse(populations, *tensor_axes(states), targets, float(steer_limit), out)
    return out


@njit(cache=True)
def _ranks_before(a, b):
    """Whether MSE a ranks before b in numpy's ascending sort (NaN last; ties: neither)."""
    return a < b or (b != b and a == a)


@njit(cache=True)
def _stage1_generation(rows, rank, mse, mu1, mu2, children, children_mse, children_mu1, children_mu2, values1, values2,
                       first, second, crosses, cut, mutates, noise, crossover_prob, mutation_prob, bounds, best, iteration):
    """Algorithm 2 stage 1, step 3, of generation `iteration` up to the children's MSE: for
    generation > 0 the ranking of the previous generation's parents and children (3b-3d), then the
    children (3e, from ga.breed's draws first, second, crosses, cut, mutates, noise) and their MF
    tables on the input values (eq. 17). Their MSE (3a) is _mse_from_tables', called apart: numba
    links a called kernel in and optimises its loops again, here about 0.5 s more to compile on a
    fresh install (1.5 s for the MF tables' loops as a kernel of their own, hence written out here).

    The parents sit in slots: rows (n_parents, 21) with their MSE (n_parents,) and MF tables mu1
    (3, n1, n_parents), mu2 (3, n2, n_parents); rank (n_parents,) lists the slots best first (the
    parents of ga.next_generation, in its order). The children's arrays hold one child per row
    (column of the tables). The ranking is numpy's stable argsort of the parents followed by the
    children, found by merging (the parents are sorted already); the children that rank among the
    best n_parents take the slots of the parents that do not."""
    n_parents, n_children = rank.shape[0], children.shape[0]
    if iteration > 0:
        # 3b: the best MSE, np.min of the parents and children (NaN if any is NaN; the parents are
        # sorted, NaN last)
        worst = mse[rank[n_parents - 1]]
        least = worst if worst != worst else mse[rank[0]]
        for c in range(n_children):
            if children_mse[c] != children_mse[c] or children_mse[c] < least:
                least = children_mse[c]
        best[iteration] = least
        # 3c: rank (stable). Only children ranking before the worst parent can be kept: sort those
        # (insertion, stable), then merge them with the parents, a parent first on a tie (it comes
        # first in the population), for the best n_parents
        order = np.empty(n_children, dtype=np.int64)
        candidates = 0
        for c in range(n_children):
            if _ranks_before(children_mse[c], worst):
                j = candidates
                while j > 0 and _ranks_before(children_mse[c], children_mse[order[j - 1]]):
                    order[j] = order[j - 1]
                    j -= 1
                order[j] = c
                candidates += 1
        merged = np.empty(n_parents, dtype=np.int64)          # a parent's slot, or -1 - (a kept child's place in order)
        parent, kept = 0, 0
        for r in range(n_parents):
            if kept < candidates and _ranks_before(children_mse[order[kept]], mse[rank[parent]]):
                merged[r] = -1 - kept
                kept += 1
            else:
                merged[r] = rank[parent]
                parent += 1
        # 3d: the new parents; kept child k moves into the slot of the parent ranked n_parents - kept + k
        for k in range(kept):
            slot, c = rank[parent + k], order[k]
            for g in range(rows.shape[1]):
                rows[slot, g] = children[c, g]
            mse[slot] = children_mse[c]
            for i in range(N_MFS):
                for a in range(mu1.shape[1]):
                    mu1[i, a, slot] = children_mu1[i, a, c]
                for b in range(mu2.shape[1]):
                    mu2[i, b, slot] = children_mu2[i, b, c]
        for r in range(n_parents):
            if merged[r] < 0:
                merged[r] = rank[parent - 1 - merged[r]]
        for r in range(n_parents):
            rank[r] = merged[r]
    # 3e: the children, by single-point crossover, Gaussian mutation and clipping (ga.breed's kernel),
    # from the slots of their two parents
    first_slot, second_slot = np.empty(n_children, dtype=np.int64), np.empty(n_children, dtype=np.int64)
    for c in range(n_children):
        first_slot[c], second_slot[c] = rank[first[c]], rank[second[c]]
    _breed(rows, first_slot, second_slot, crosses, cut, mutates, noise, crossover_prob, mutation_prob,
           bounds[0], bounds[1], bounds[2], children)
    # eq. (17): the children's MF tables, MF i of input 1 (2) having its centre and width at genes
    # i and 6 + i (3 + i and 9 + i). An MF a child carries unchanged from one of its two parents
    # is copied from that parent's table, else evaluated
    for gene in (0, N_MFS):
        parent_tables, values, tables = (mu1, values1, children_mu1) if gene == 0 else (mu2, values2, children_mu2)
        for c in range(n_children):
            for i in range(N_MFS):
                center, sigma = children[c, gene + i], children[c, gene + 2 * N_MFS + i]
                source = -1
                for slot in (first_slot[c], second_slot[c]):
                    if source < 0 and center == rows[slot, gene + i] and sigma == rows[slot, gene + 2 * N_MFS + i]:
                        source = slot
                if source >= 0:
                    for a in range(values.shape[0]):
                        tables[i, a, c] = parent_tables[i, a, source]
                else:
                    for a in range(values.shape[0]):
                        tables[i, a, c] = membership(values[a], center, sigma)


def _fit_lookup_table(rng, population, iterations, n_parents, crossover_prob, mutation_prob, step, low, high,
                      values1, values2, index1, index2, targets, steer_limit):
    """Algorithm 2 stage 1, step 3, for one robot: `iterations` generations of the GA on eq. (20).
    Returns (final population sorted by MSE, its MSE, the best MSE of each generation).

    The population is held as parents and children, each with its MSE and its MF tables on the
    input values. Exact shortcuts, as eq. (20) and (17) depend on the chromosome alone (unlike
    stage 2's fitness): a parent keeps its MSE and tables, a child copies the MF tables it
    inherited unchanged, and the ranking merges the (sorted) parents with the children. Each
    generation is numpy's draws (ga.breed's, into buffers reused across generations) and two
    compiled kernels, called from here (the whole loop in one kernel would cost seconds more
    to compile on a fresh install, for a few milliseconds saved a run)."""
    n1, n2, size = values1.shape[0], values2.shape[0], population.shape[0]
    n_children, genes = size - n_parents, population.shape[1]
    # generation 0, all parents: MF tables (eq. 17), 3a: MSE (eq. 20), 3b: best, 3c: rank (stable), 3d: parents
    population = np.ascontiguousarray(population, dtype=float)
    mu1, mu2, mse = np.empty((N_MFS, n1, size)), np.empty((N_MFS, n2, size)), np.empty(size)
    membership_tables(population, values1, values2, mu1, mu2)
    _mse_from_tables(population, mu1, mu2, index1, index2, targets, steer_limit, mse)
    best = np.empty(iterations)
    best[0] = mse.min()
    kept = np.argsort(mse, kind="stable")[:n_parents]
    rows, mse = np.ascontiguousarray(population[kept]), np.ascontiguousarray(mse[kept])
    mu1, mu2 = np.ascontiguousarray(mu1[:, :, kept]), np.ascontiguousarray(mu2[:, :, kept])
    rank = np.arange(n_parents, dtype=np.int64)                       # slot of each parent, best first
    children, children_mse = np.empty((n_children, genes)), np.empty(n_children)
    children_mu1, children_mu2 = np.empty((N_MFS, n1, n_children)), np.empty((N_MFS, n2, n_children))
    crosses, mutates, noise = np.empty(n_children), np.empty((n_children, genes)), np.empty((n_children, genes))
    bounds = np.ascontiguousarray(np.stack((step, low, high)), dtype=float)
    crossover_prob, mutation_prob = float(crossover_prob), float(mutation_prob)    # one kernel signature
    # ga.breed's draws, the same calls in the same order with the same arguments, given as 0-d arrays:
    # Generator.integers converts Python ints (np.asarray, np.prod(size)) a few microseconds slower,
    # a twentieth of stage 1's time; `out` is filled as a new array would be
    zero, one, parents_, genes_, size_ = (np.array(value, dtype=np.int64) for value in (0, 1, n_parents, genes, n_children))
    for iteration in range(iterations):
        # 3e: the draws of ga.breed: first parent, second parent, crosses, cut, mutates, noise
        first = rng.integers(zero, parents_, size=size_)
        second = rng.integers(zero, parents_, size=size_)
        rng.random(out=crosses)
        cut = rng.integers(one, genes_, size=size_) if genes > 1 else np.zeros(n_children, dtype=np.int64)
        rng.random(out=mutates)
        rng.standard_normal(out=noise)
        _stage1_generation(rows, rank, mse, mu1, mu2, children, children_mse, children_mu1, children_mu2, values1, values2,
                           first, second, crosses, cut, mutates, noise, crossover_prob, mutation_prob, bounds, best,
                           iteration)                                                      # 3b-3d, 3e, eq. (17)
        _mse_from_tables(children, children_mu1, children_mu2, index1, index2, targets, steer_limit, children_mse)   # 3a
    population, mse = np.concatenate((rows[rank], children)), np.concatenate((mse[rank], children_mse))
    order = np.argsort(mse, kind="stable")
    return population[order], mse[order], best


def fit_stage1(lookup_tables: list[dict], game: GameConfig, config: GAConfig, rng: np.random.Generator,
               *, quiet: bool = True) -> Stage1Result:
    """Algorithm 2 stage 1 for both robots, as the paper timed it: a GA fits a fuzzy controller to
    the visited states' greedy actions (eq. 20); the populations come back sorted by MSE."""
    populations, history = [], np.zeros((config.iterations, 2))
    for role in progress_bar((PURSUER, EVADER), desc="stage 1: GA on the lookup tables' MSE", quiet=quiet):
        table = lookup_tables[role]
        visited = np.asarray(table["visited"], dtype=bool)
        if not visited.any():
            visited = np.ones_like(visited)
        states, targets = np.asarray(table["states"])[visited], np.asarray(table["action"])[visited]   # step 1
        limit = game.steer_limits[role]
        low, high = parameter_bounds(limit)
        population = initial_population(rng, low, high, config.population)                        # step 2
        # step 3: every generation (a: MSE by eq. 20, c-e: rank, parents, children), the same
        # operators and draws as ga.next_generation
        population, _, history[:, role] = _fit_lookup_table(
            rng, population, config.iterations, parent_count(config, config.population), config.crossover_prob,
            config.mutation_prob, config.mutation_scale * (high - low), low, high,
            *tensor_axes(states), np.ascontiguousarray(targets, dtype=float), float(limit))
        populations.append(population)
    return Stage1Result(populations, history)


def select_stage1(fitted: Stage1Result, game: GameConfig, config: GAConfig, *, mode: str = "kinematic",
                  physics: PhysicsConfig | None = None) -> Stage1Result:
    """The reported pair of a fitted stage 1, chosen by config.select (closed-loop capture time on
    validation starts, in `mode`; not in the paper, and it draws from no training generator)."""
    chosen, scores = select_controllers(fitted.populations, game, config, capture_time_fitness(config.plays * game.control_period),
                                        (True, False), mode=mode, physics=physics)
    return Stage1Result(fitted.populations, fitted.best_mse, chosen, scores)


def stage1(lookup_tables: list[dict], game: GameConfig, config: GAConfig, rng: np.random.Generator,
           *, quiet: bool = True, mode: str = "kinematic", physics: PhysicsConfig | None = None) -> Stage1Result:
    """Algorithm 2 stage 1 (:func:`fit_stage1`), then the reported pair chosen by config.select
    (:func:`select_stage1`)."""
    return select_stage1(fit_stage1(lookup_tables, game, config, rng, quiet=quiet), game, config, mode=mode, physics=physics)


def stage2(stage1_result: Stage1Result, game_config: GameConfig, config: GAConfig, rng: np.random.Generator,
           *, mode: str = "kinematic", physics: PhysicsConfig | None = None, quiet: bool = True,
           resume: CoevolutionResult | None = None, on_checkpoint=None) -> CoevolutionResult:
    """Algorithm 2 stage 2: start from the best `population` controllers of stage 1 (step 1), then
    co-evolve on the capture time, ascending for the pursuer and descending for the evader."""
    populations = []
    for population in stage1_result.populations:
        take = np.arange(config.population) % population.shape[0]
        populations.append(population[take])
    game = population_game(game_config, config.population, mode, physics)
    fitness = capture_time_fitness(config.plays * game_config.control_period)
    try:
        result = coevolve(game, populations, config, rng, fitness, minimize=(True, False),
                          desc="stage 2: closed-loop GA", quiet=quiet, resume=resume, on_checkpoint=on_checkpoint)
    finally:
        game.close()
    return with_selection(result, game_config, config, fitness, (True, False), mode=mode, physics=physics)
