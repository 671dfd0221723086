"""The work of one training, counted from its configuration before it runs: per stage of
:func:`pe_mujoco.study.pipeline.driver.train` (the keys of its `learning_time_s`), the most units
that stage can do, every game played to its last period:

    phase1             plays of Q(lambda)'s one game: episodes x max_plays
    stage1             controller-state evaluations of the fit (eq. 20): 2 robots x the tables'
                       states x (the first population + each generation's children)
    stage1_validation  game-plays of the round robin that picks stage 1's pair (GAConfig.select)
    stage2, reward_ga  game-plays of the GA's generations (population x plays each), then of its round robin

    train_work("qlbgfc", config)     # {"phase1": 100000, "stage1": 436260, "stage1_validation": 600000, ...}

A stage's seconds per unit are measured, not modelled (:mod:`pe_mujoco.study.bench.estimate` and
the job runner's ETA): games end at capture, so a unit costs less than a full game's share.
"""
from __future__ import annotations

from ...control.tabular import states_per_axis
from ...core.config import GAConfig, RunConfig
from ...learn.coevolution import candidate_count, parents_kept
from ...learn.ga import parent_count
from . import techniques as tech


def selection_plays(ga: GAConfig, ranked_rows: int | None = None) -> int:
    """Game-plays of :func:`pe_mujoco.learn.coevolution.select_controllers` on two populations of
    ga.population rows: k x k candidate pairs from every validation start (0 for select = "last")."""
    if ga.select == "last":
        return 0
    k = candidate_count(ga, [ga.population, ga.population], ranked_rows)
    return k * k * ga.validation_starts * ga.plays


def coevolution_plays(ga: GAConfig) -> int:
    """Game-plays of one GA run (:func:`pe_mujoco.learn.coevolution.coevolve`) and its choice."""
    return ga.iterations * ga.population * ga.plays + selection_plays(ga, parents_kept(ga))


def train_work(trainer: str, config: RunConfig) -> dict[str, int]:
    """{stage: units} of driver.train(trainer, config); see the module doc."""
    if trainer not in tech.TRAINERS:
        raise ValueError(f"trainer must be one of {list(tech.TRAINERS)}, got {trainer!r}")
    work = {}
    if trainer in ("qlambda", "qlbgfc"):
        work["phase1"] = config.qlambda.episodes * config.qlambda.max_plays
    if trainer == "qlbgfc":
        s1 = config.stage1
        children = s1.population - parent_count(s1, s1.population)
        work["stage1"] = 2 * states_per_axis(config.qlambda) ** 2 * (s1.population + s1.iterations * children)
        work["stage1_validation"] = selection_plays(s1)
        work["stage2"] = coevolution_plays(config.stage2)
    if trainer == "reward_ga":
        work["reward_ga"] = coevolution_plays(config.reward_ga)
    return work


__all__ = ["coevolution_plays", "selection_plays", "train_work"]
