"""The one training driver: one trainer (technique) in one mode from a RunConfig, checkpointed,
resumable and timed stage by stage. `reproduce`, `compare`/`sweep` jobs and `bench` all call it.

    result = train("qlbgfc", config, out / "checkpoint", quiet=True, log=print, resume=False)
    result.learning_time_s          # {"phase1": s, "stage1": s, "stage1_validation": s, "stage2": s}
    result.policies("qlambda", config)   # (pursuer, evader) policy objects; qlbgfc also yields qlambda

Trainers (see :mod:`pe_mujoco.study.pipeline.techniques`):
    qlambda     phase 1, Algorithm 1 (Q(lambda) lookup tables)
    qlbgfc      phase 1, then Algorithm 2 stage 1 (GA on the tables' MSE) and stage 2 (closed-loop GA)
    reward_ga   the reward-based GA

Random streams: qlambda and qlbgfc draw from np.random.default_rng(seed), the reward-based GA
from np.random.default_rng([seed, 1]); a trainer's result never depends on which other trainers
ran, and QLBGFC's phase 1 is bit for bit the Q(lambda) technique of the same seed.

Reported controllers: stage 1, stage 2 and the reward-based GA each choose theirs by GAConfig.select
(validation starts of their own stream; the choice never draws from the trainer's generator, so
training is the same under either option); the choice is saved in the stage's checkpoint.

Learning times (s): "stage1" is the GA fit alone (Algorithm 2 stage 1, what the paper timed) and
"stage1_validation" the choice of stage 1's reported pair, which the paper does not have; the
wall time of QLBGFC is phase1 + stage1 + stage1_validation + stage2 ("stage2" and "reward_ga"
include their own choice).

Checkpoints (`checkpoint` folder; None: none): phase1.npz after phase 1, stage1.npz after stage 1,
stage2.npz / reward_ga.npz every 10 GA iterations and at the end, each with the Generator's state
and a fingerprint of the configuration sections it depends on. resume=True continues (or reuses)
them, and a resumed run ends with exactly the results of an uninterrupted one; a checkpoint made
under another configuration is refused. resume=False discards this trainer's checkpoints first.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from pathlib import Path

from ...control import policy_files
from ...control.policies import ClassicalPolicy, FuzzyPolicy, LookupTablePolicy
from ...core.config import EVADER, PURSUER, ROLES, RunConfig
from ...core.errors import ConfigError
from ...learn import qlambda, qlbgfc, reward_ga, team_qlambda
from ...learn.coevolution import CoevolutionResult
from ..runs.checkpoint import Checkpoint, fingerprint
from . import techniques as tech

STAGES = {"qlambda": ("phase1",), "qlbgfc": ("phase1", "stage1", "stage2"), "reward_ga": ("reward_ga",)}
# the configuration sections each stage's result depends on (besides mode, seed and physics)
DEPENDS_ON = {"phase1": ("game", "qlambda"), "stage1": ("game", "qlambda", "stage1"),
              "stage2": ("game", "qlambda", "stage1", "stage2"), "reward_ga": ("game", "reward_ga")}


def stage_fingerprint(config: RunConfig, stage: str, trainer: str) -> str:
    """What a stage's checkpoint must have been made under: its sections, mode, seed, random
    stream and the physics options that change results (not the thread count)."""
    data = {name: dataclasses.asdict(getattr(config, name)) for name in DEPENDS_ON[stage]}
    physics = dataclasses.asdict(config.physics)
    physics.pop("threads")
    data.update(stage=stage, mode=config.mode, seed=config.seed, stream=tech.TECHNIQUES[trainer].stream, physics=physics)
    return fingerprint(data)


@dataclass
class TrainedTechnique:
    """One trainer's result: its stages' results and their learning times (s)."""

    trainer: str
    mode: str
    seed: int
    learning_time_s: dict = field(default_factory=dict)
    phase1: qlambda.QLambdaResult | None = None
    stage1: qlbgfc.Stage1Result | None = None
    stage2: CoevolutionResult | None = None
    reward_ga: CoevolutionResult | None = None

    @property
    def techniques(self) -> tuple[str, ...]:
        """The techniques whose controllers this result holds."""
        return tech.PROVIDES[self.trainer]

    def lookup_tables(self) -> list[dict]:
        return [self.phase1.lookup_table(PURSUER), self.phase1.lookup_table(EVADER)]

    def controllers(self, technique: str):
        """[pursuer, evader] fuzzy parameters of a GA technique."""
        self._check(technique)
        if technique == "qlbgfc":
            return self.stage2.best
        if technique == "reward_ga":
            return self.reward_ga.best
        raise ValueError(f"{technique} has no fuzzy controllers")

    def policies(self, technique: str, config: RunConfig) -> tuple:
        """(pursuer, evader) policy objects of `technique`."""
        self._check(technique)
        if technique == "qlambda":
            tables = self.lookup_tables()
            return tuple(LookupTablePolicy(r, tables[r]["action"], config.qlambda) for r in (PURSUER, EVADER))
        params = self.controllers(technique)
        return tuple(FuzzyPolicy(r, params[r], config.game) for r in (PURSUER, EVADER))

    def save_policies(self, folder: Path, config: RunConfig) -> list[Path]:
        """`<technique>_<role>.json` for every technique held (and QLBGFC's stage 1 as `stage1_<role>.json`)."""
        folder, written, game = Path(folder), [], config.game
        for role in (PURSUER, EVADER):
            name = ROLES[role]
            if self.phase1 is not None:
                table = self.phase1.lookup_table(role)
                written.append(policy_files.save_lookup_table(folder / f"qlambda_{name}.json", role, table["action"],
                                                              self.phase1.role_q_table(role), game, config.qlambda))
            if self.stage2 is not None:
                written.append(policy_files.save_controller(folder / f"qlbgfc_{name}.json", role, self.stage2.best[role],
                                                            game, "qlbgfc"))
                written.append(policy_files.save_controller(folder / f"stage1_{name}.json", role, self.stage1.best[role],
                                                            game, "qlbgfc-stage1"))
            if self.reward_ga is not None:
                written.append(policy_files.save_controller(folder / f"reward_ga_{name}.json", role,
                                                            self.reward_ga.best[role], game, "reward_ga"))
        return written

    def curves(self) -> dict:
        """Learning curves: q_norm (episodes, 2) of phase 1, ga_best (iterations, 2) of the closing GA."""
        curves = {}
        if self.phase1 is not None:
            curves["q_norm"] = self.phase1.q_norm
        ga = self.stage2 if self.stage2 is not None else self.reward_ga
        if ga is not None:
            curves["ga_best"] = ga.best_fitness
        return curves

    def _check(self, technique: str) -> None:
        if technique not in self.techniques:
            raise ValueError(f"a {self.trainer} training holds {list(self.techniques)}, not {technique!r}")


def _quiet_log(*_args) -> None:
    pass


def train(trainer: str, config: RunConfig, checkpoint: Path | None = None, *, quiet: bool = True, log=None,
          resume: bool = False) -> TrainedTechnique:
    """Train one technique (`qlambda`, `qlbgfc` or `reward_ga`) in config.mode; see the module doc."""
    if trainer not in tech.TRAINERS:
        raise ConfigError(f"technique to train must be one of {list(tech.TRAINERS)}, got {trainer!r}")
    log = log or _quiet_log
    store = None if checkpoint is None else Checkpoint(checkpoint)
    if store is not None and not resume:
        store.discard(STAGES[trainer])
    rng = tech.rng(trainer, config.seed)
    options = dict(mode=config.mode, physics=config.physics, quiet=quiet)
    result = TrainedTechnique(trainer, config.mode, config.seed)
    times = result.learning_time_s

    def restore(stage: str):
        """(arrays, meta) of the stage's checkpoint, rng restored; None when there is none."""
        if store is None or not store.has(stage):
            return None
        return store.load(stage, rng, expect=stage_fingerprint(config, stage, trainer))

    def save(stage: str, arrays: dict, **meta) -> None:
        if store is not None:
            store.save(stage, rng, arrays, fingerprint=stage_fingerprint(config, stage, trainer), **meta)

    def ga_stage(stage: str, run):
        """A GA that checkpoints every 10 iterations: continue / reuse its checkpoint, or run it."""
        resumed, seconds = None, 0.0
        saved = restore(stage)
        if saved is not None:
            arrays, meta = saved
            resumed, seconds = CoevolutionResult.from_arrays(arrays, meta["iterations_done"]), meta["seconds"]
            if meta["done"]:
                times[stage] = seconds
                return resumed
            log(f"{stage}: resuming at iteration {resumed.iterations_done}")
        start = time.perf_counter()

        def on_checkpoint(partial, done=False):
            save(stage, partial.arrays(), iterations_done=partial.iterations_done, done=done,
                 seconds=seconds + time.perf_counter() - start)
        finished = run(resumed, on_checkpoint if store is not None else None)
        times[stage] = seconds + time.perf_counter() - start
        save(stage, finished.arrays(), iterations_done=finished.iterations_done, done=True, seconds=times[stage])
        return finished

    if trainer in ("qlambda", "qlbgfc"):                                       # Algorithm 1
        saved = restore("phase1")
        learner = team_qlambda if config.game.is_team else qlambda          # a team game: Algorithm 1 for teams
        results = team_qlambda.TeamQLambdaResult if config.game.is_team else qlambda.QLambdaResult
        if saved is not None:
            arrays, meta = saved
            result.phase1, times["phase1"] = results.from_arrays(arrays, config.qlambda, config.game), meta["seconds"]
        else:
            start = time.perf_counter()
            result.phase1 = learner.train(config.game, config.qlambda, rng, **options)
            times["phase1"] = time.perf_counter() - start
            save("phase1", result.phase1.arrays(), seconds=times["phase1"])
        log(f"phase 1 (Q(lambda)) done in {times['phase1']:.1f} s: "
            f"{result.phase1.capture_rate:.0%} of episodes ended in capture"
            + (f", {int(result.phase1.episode_failed.sum())} failed" if result.phase1.episode_failed.any() else ""))
    if trainer == "qlbgfc":                                                   # Algorithm 2, stage 1
        saved = restore("stage1")
        if saved is not None:
            arrays, meta = saved
            result.stage1 = qlbgfc.Stage1Result([arrays["pursuer"], arrays["evader"]], arrays["best_mse"],
                                                arrays.get("chosen"), arrays.get("validation_scores"))
            times["stage1"] = meta["seconds"]
            times["stage1_validation"] = meta.get("validation_seconds", 0.0)   # older checkpoints: inside "seconds"
        else:
            start = time.perf_counter()
            fitted = qlbgfc.fit_stage1(result.lookup_tables(), config.game, config.stage1, rng, quiet=quiet)
            times["stage1"] = time.perf_counter() - start              # the GA fit, as the paper timed stage 1
            start = time.perf_counter()
            result.stage1 = qlbgfc.select_stage1(fitted, config.game, config.stage1, mode=config.mode, physics=config.physics)
            times["stage1_validation"] = time.perf_counter() - start   # choosing the reported pair (not in the paper)
            selection = {} if result.stage1.chosen is None else {"chosen": result.stage1.chosen}
            if result.stage1.validation_scores is not None:
                selection["validation_scores"] = result.stage1.validation_scores
            save("stage1", {"pursuer": result.stage1.populations[PURSUER], "evader": result.stage1.populations[EVADER],
                            "best_mse": result.stage1.best_mse, **selection}, seconds=times["stage1"],
                 validation_seconds=times["stage1_validation"])
        result.stage2 = ga_stage("stage2", lambda resumed, on_checkpoint: qlbgfc.stage2(        # stage 2
            result.stage1, config.game, config.stage2, rng, resume=resumed, on_checkpoint=on_checkpoint, **options))
        log(f"phase 2 (QLBGFC stages 1, 2) done in {times['stage1'] + times['stage1_validation'] + times['stage2']:.1f} s")
    if trainer == "reward_ga":
        result.reward_ga = ga_stage("reward_ga", lambda resumed, on_checkpoint: reward_ga.train(
            config.game, config.reward_ga, rng, resume=resumed, on_checkpoint=on_checkpoint, **options))
        log(f"reward-based GA done in {times['reward_ga']:.1f} s")
    return result


def train_all(techniques, config: RunConfig, checkpoint: Path | None = None, *, quiet: bool = True, log=None,
              resume: bool = False) -> dict[str, TrainedTechnique]:
    """Each learned technique in `techniques`, by the fewest trainers: {trainer: result}."""
    return {trainer: train(trainer, config, checkpoint, quiet=quiet, log=log, resume=resume)
            for trainer in tech.trainers_for(techniques)}


def policies_of(technique: str, trained: dict[str, TrainedTechnique], config: RunConfig) -> tuple:
    """(pursuer, evader) of any technique, classical included, from train_all's results."""
    if technique == "classical":
        return ClassicalPolicy(PURSUER, config.game), ClassicalPolicy(EVADER, config.game)
    return trained[tech.trainer_of(technique, [t for r in trained.values() for t in r.techniques])].policies(technique, config)


__all__ = ["STAGES", "TrainedTechnique", "policies_of", "stage_fingerprint", "train", "train_all"]
