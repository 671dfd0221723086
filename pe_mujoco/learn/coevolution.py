"""Co-evolution of a pursuer and an evader population in closed-loop games (Algorithm 2 stage 2,
and the reward-based GA): chromosome j of the pursuer population plays chromosome j of the
evader population, all P games of an iteration in one batched rollout, from one new random
evader start per iteration.

Team games (game.pursuers or game.evaders above 1) co-evolve team controllers: chromosome j is
the pursuers' shared controller, playing the evaders' shared controller j in a team game from
one new random team start per iteration (:meth:`~pe_mujoco.core.team_game.TeamGame.random_starts`);
a game's capture time is the team's (the last capture under game.end = all, the first under
first), its rewards each team's summed eq. (8) rewards (:func:`population_games`).

The reported controller of each population (`CoevolutionResult.best`) is chosen by
:func:`select_controllers` as `GAConfig.select` says: index 0 of the last ranking ("last"), or
the best of the top `candidates` in a round robin on validation starts ("validation"), which
draw from VALIDATION_SEED, a stream of their own (never the run's generator, so the choice does
not change training, and never the held-out evaluation's starts)."""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..control.fuzzy import parameter_bounds
from ..control.policies import FuzzyPolicy
from ..control.rollout import Rollout, play_games
from ..control.teams import TeamPlayers, play_team_games
from ..core.config import EVADER, PURSUER, GAConfig, GameConfig, PhysicsConfig
from ..core.game import BatchedGame
from ..core.progress import progress_bar
from ..core.team_game import TeamGame
from .ga import next_generation, parent_count

# A fitness maps the iteration's rollout to (pursuer fitness (P,), evader fitness (P,)).
Fitness = Callable[[Rollout], tuple[np.ndarray, np.ndarray]]


@dataclass
class CoevolutionResult:
    populations: list[np.ndarray]     # [pursuer, evader] (P, 21), parents first, best at index 0
    best_fitness: np.ndarray          # (iterations, 2) best of each population per iteration
    mean_fitness: np.ndarray          # (iterations, 2)
    starts: np.ndarray                # (iterations, 2) the evader start of each iteration
    iterations_done: int = 0          # < iterations while the run is unfinished (a checkpoint)
    chosen: np.ndarray | None = None  # (2,) the reported row of each population (None: row 0)
    validation_scores: np.ndarray | None = None   # (2, candidates) mean validation fitness, when selected so

    def arrays(self) -> dict:
        arrays = {"pursuer": self.populations[PURSUER], "evader": self.populations[EVADER],
                  "best_fitness": self.best_fitness, "mean_fitness": self.mean_fitness, "starts": self.starts,
                  "chosen": np.asarray(self.chosen if self.chosen is not None else (0, 0), dtype=np.int64)}
        if self.validation_scores is not None:
            arrays["validation_scores"] = self.validation_scores
        return arrays

    @classmethod
    def from_arrays(cls, arrays: dict, iterations_done: int) -> CoevolutionResult:
        chosen = arrays.get("chosen")
        return cls([arrays["pursuer"], arrays["evader"]], arrays["best_fitness"], arrays["mean_fitness"],
                   arrays["starts"], iterations_done, None if chosen is None else np.asarray(chosen, dtype=np.int64),
                   arrays.get("validation_scores"))

    @property
    def best(self) -> list[np.ndarray]:
        """The reported [pursuer, evader] controllers (see :func:`select_controllers`)."""
        chosen = self.chosen if self.chosen is not None else (0, 0)
        return [self.populations[PURSUER][int(chosen[PURSUER])], self.populations[EVADER][int(chosen[EVADER])]]

    @property
    def last(self) -> list[np.ndarray]:
        """Index 0 of the last generation's ranking ([pursuer, evader]), what select = "last" reports."""
        return [self.populations[PURSUER][0], self.populations[EVADER][0]]


def population_game(game_config: GameConfig, batch_size: int, mode: str = "kinematic",
                    physics: PhysicsConfig | None = None):
    """The batched game of populations: a TeamGame for a team game, else the 1v1 BatchedGame."""
    if game_config.is_team:
        return TeamGame(game_config, batch_size, mode, physics)
    return BatchedGame(game_config, batch_size, mode, physics)


def random_starts(game, rng: np.random.Generator, count: int) -> np.ndarray:
    """Training starts: evader positions (count, 2) in 1v1, team poses (count, R, 3) in a team game."""
    if isinstance(game, TeamGame):
        return game.random_starts(rng, count)
    return game.random_evader_starts(rng, count)


def population_games(game, pursuers: np.ndarray, evaders: np.ndarray, starts, plays: int) -> Rollout:
    """Game b of fuzzy controller pursuers[b] against evaders[b] ((B, 21) each) from `starts`
    (one start or one per game). A team game's pursuers share their row's controller, and so do
    its evaders; its capture time is the team's (NaN: not every evader caught under end = all),
    its reward_sum each team's summed eq. (8) rewards [pursuers, evaders]."""
    config = game.config
    pursuer, evader = FuzzyPolicy(PURSUER, pursuers, config), FuzzyPolicy(EVADER, evaders, config)
    if not isinstance(game, TeamGame):
        return play_games(game, pursuer, evader, starts, plays)
    outcome = play_team_games(game, TeamPlayers(config, pursuer, evader), starts, plays)
    n = config.pursuers
    reward = np.stack([outcome.reward_sum[:, :n].sum(axis=1), outcome.reward_sum[:, n:].sum(axis=1)], axis=1)
    return Rollout(outcome.team_time, reward, outcome.plays, None, outcome.failed, game.failure_reason.copy())


def coevolve(game: BatchedGame | TeamGame, populations: list[np.ndarray], config: GAConfig, rng: np.random.Generator,
             fitness: Fitness, minimize: tuple[bool, bool], *, desc: str, quiet: bool = True,
             resume: CoevolutionResult | None = None, on_checkpoint=None, checkpoint_every: int = 10) -> CoevolutionResult:
    """Run the GA's iterations; `resume` continues a checkpoint (with `rng` restored to its state),
    and `on_checkpoint(result)` is called every `checkpoint_every` iterations."""
    if game.batch_size != config.population or any(p.shape[0] != config.population for p in populations):
        raise ValueError(f"game batch and both populations must have ga.population = {config.population} rows")
    bounds = [parameter_bounds(limit) for limit in game.config.steer_limits]
    start_shape = (game.robots, 3) if isinstance(game, TeamGame) else (2,)
    if resume is None:
        populations = [p.copy() for p in populations]
        best, mean = (np.zeros((config.iterations, 2)) for _ in range(2))
        starts = np.zeros((config.iterations, *start_shape))       # each iteration's start
        first = 0
    else:
        populations = [p.copy() for p in resume.populations]
        best, mean, starts = resume.best_fitness.copy(), resume.mean_fitness.copy(), resume.starts.copy()
        first = resume.iterations_done
    for iteration in progress_bar(range(first, config.iterations), desc=desc, quiet=quiet,
                                  total=config.iterations - first):
        starts[iteration] = random_starts(game, rng, 1)[0]                              # step 2a
        rollout = population_games(game, populations[PURSUER], populations[EVADER], starts[iteration],
                                   config.plays)                                         # steps 2b i-vi
        scores = fitness(rollout)
        for role in (PURSUER, EVADER):
            score = np.asarray(scores[role], dtype=float)
            played = score[np.isfinite(score)]                   # failed games ranked last, kept out of the curves
            best[iteration, role] = (played.min() if minimize[role] else played.max()) if played.size else np.nan
            mean[iteration, role] = played.mean() if played.size else np.nan
            low, high = bounds[role]
            populations[role] = next_generation(rng, populations[role], score, minimize=minimize[role],
                                                config=config, low=low, high=high)     # steps 2d-f
        done = iteration + 1
        if on_checkpoint is not None and done < config.iterations and done % checkpoint_every == 0:
            on_checkpoint(CoevolutionResult(populations, best, mean, starts, done))
    return CoevolutionResult(populations, best, mean, starts, config.iterations)


def capture_time_fitness(horizon_s: float) -> Fitness:
    """Stage 2: the capture time, an escape counting as the whole horizon (both populations score it;
    the pursuer's is sorted ascending, the evader's descending)."""
    def fitness(rollout: Rollout):
        time = np.where(rollout.captured, rollout.capture_time, horizon_s)
        # a failed game (diverged physics) is neither: it ranks last for both populations
        return np.where(rollout.failed, np.inf, time), np.where(rollout.failed, -np.inf, time)
    return fitness


def reward_fitness(rollout: Rollout):
    """Reward-based GA: each robot's summed eq. (8) reward over the game, which both maximise
    (a failed game ranks last for both)."""
    return tuple(np.where(rollout.failed, -np.inf, rollout.reward_sum[:, role]) for role in (PURSUER, EVADER))


# The validation starts' own stream (training draws from default_rng(seed) or [seed, 1]; the
# held-out evaluation of pe_mujoco.study.studies.seeds from its own constant).
VALIDATION_SEED = 51_2009


def validation_starts(game, count: int) -> np.ndarray:
    """Starts of the training distribution, the same for every run and seed: (count, 2) evader
    positions, or (count, R, 3) team poses."""
    return random_starts(game, np.random.default_rng(VALIDATION_SEED), count)


def candidate_count(config: GAConfig, population_sizes, ranked_rows: int | None = None) -> int:
    """How many of each population's first rows are candidates: at most `config.candidates`, the
    population and `ranked_rows` (the rows that were ranked, e.g. the GA's parents)."""
    limit = min([config.candidates, *population_sizes] + ([ranked_rows] if ranked_rows else []))
    return max(1, int(limit))


def parents_kept(config: GAConfig) -> int:
    """The ranked rows at the head of a final GA population (next_generation's parents)."""
    return parent_count(config, config.population)


def _distinct_rows(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(the distinct rows in order of first appearance, each row's index among them); rows are
    the same when equal bit for bit."""
    slots: dict[bytes, int] = {}
    firsts, copy = [], np.empty(len(rows), dtype=np.int64)
    for r, row in enumerate(rows):
        if row.tobytes() not in slots:
            slots[row.tobytes()] = len(firsts)
            firsts.append(r)
        copy[r] = slots[row.tobytes()]
    return rows[firsts], copy


def select_controllers(populations: list[np.ndarray], game_config: GameConfig, config: GAConfig, fitness: Fitness,
                       minimize: tuple[bool, bool], *, mode: str = "kinematic", physics: PhysicsConfig | None = None,
                       ranked_rows: int | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """(chosen rows (2,), validation scores (2, k) or None) of the final [pursuer, evader] populations,
    each ranked best first. select = "last": rows (0, 0). select = "validation": each of the first k
    pursuers plays each of the first k evaders from every validation start for `config.plays`
    periods; a candidate's score is its mean fitness over those k x starts games, and the best
    score is chosen (a tie keeps the lower row, so row 0 wins unless another is strictly better)."""
    if config.select == "last":
        return np.zeros(2, dtype=np.int64), None
    k = candidate_count(config, [p.shape[0] for p in populations], ranked_rows)
    n_starts = config.validation_starts
    # a game depends only on its two controllers and its start, and a GA's final population repeats
    # its best rows: each distinct (pursuer, evader) pair plays once, for all the copies of the pair
    (pursuers, copy_p), (evaders, copy_e) = _distinct_rows(populations[PURSUER][:k]), _distinct_rows(populations[EVADER][:k])
    n_p, n_e = len(pursuers), len(evaders)
    rows_p = np.repeat(np.arange(n_p), n_e * n_starts)         # distinct game (a * n_e + b) * n_starts + s
    rows_e = np.tile(np.repeat(np.arange(n_e), n_starts), n_p)
    game = population_game(game_config, n_p * n_e * n_starts, mode, physics)
    try:
        drawn = validation_starts(game, n_starts)
        starts = np.tile(drawn, (n_p * n_e,) + (1,) * (drawn.ndim - 1))
        played = population_games(game, pursuers[rows_p], evaders[rows_e], starts, config.plays)
    finally:
        game.close()
    # every (pursuer i, evader j, start s) game of the round robin: game (i * k + j) * n_starts + s
    games = ((copy_p[:, None, None] * n_e + copy_e[None, :, None]) * n_starts + np.arange(n_starts)).ravel()
    result = fitness(Rollout(played.capture_time[games], played.reward_sum[games], played.plays[games], None,
                             played.failed[games], played.failure_reason[games]))
    scores = np.stack([np.asarray(result[role], dtype=float).reshape(k, k, n_starts).mean(axis=2)
                       for role in (PURSUER, EVADER)])                            # (2, k, k): over the starts
    mean = np.stack([scores[PURSUER].mean(axis=1), scores[EVADER].mean(axis=0)])   # over opponents (and starts)
    chosen = np.array([int(np.argmin(mean[r]) if minimize[r] else np.argmax(mean[r])) for r in (PURSUER, EVADER)],
                      dtype=np.int64)
    return chosen, mean


def with_selection(result: CoevolutionResult, game_config: GameConfig, config: GAConfig, fitness: Fitness,
                   minimize: tuple[bool, bool], *, mode: str = "kinematic",
                   physics: PhysicsConfig | None = None) -> CoevolutionResult:
    """The finished `result` with its reported controllers chosen by `config.select`."""
    result.chosen, result.validation_scores = select_controllers(
        result.populations, game_config, config, fitness, minimize, mode=mode, physics=physics,
        ranked_rows=parents_kept(config))
    return result
