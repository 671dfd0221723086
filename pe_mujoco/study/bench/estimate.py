"""How long a study (`pe-mujoco compare` / `sweep`) will take, said before it starts.

    estimate = study_estimate(train_jobs, eval_jobs, workers=2, threads=1)    # compare.study_jobs' jobs
    estimate.line()       # "estimated 4 min 10 s (upper bound 5 min 20 s if no game ends early) for ..."
    estimate.lines()      # that line, then the work, the rates measured and the time per job

Cost model. Each job's work is counted from its own configuration (:func:`job_work`) in blocks
of one *path* through the code, each costed at rates measured here (:func:`calibrate`):

    path        where                                        cost
    phase1      Q(lambda): episodes of one game              episodes x s per episode + plays / plays per s
    fused       kinematic fuzzy-vs-fuzzy games (GA,          batches x s per call + game-plays / game-plays per s
                selection, evaluation): one compiled call
    stepped     the batched game's loop: every game in       batches x s per call + periods x s per period
                physics; kinematic evaluation games of the     + game-plays x s per game-period
                classical and lookup-table players, and the    (physics: a game-period is `substeps` MuJoCo steps)
                recorded ones
    fit         stage 1: the GA on eq. (20), every           controller evaluations / evaluations per s
                controller at every Q(lambda) state
    generation  the GA's operators (stage 2, reward GA)      chromosomes x s per chromosome

Phase 1's rates are Q(lambda)'s own episodes in each mode (compiled in kinematic mode, the plain
loop in physics), on short episodes that do not end.

Calibration. :func:`calibrate` measures these rates in a second or two per mode (a few more in
physics, whose Q(lambda) episodes are MuJoCo's; more under load, and a
first call on a fresh install also compiles numba's kernels first) with the thread count each job
will have (compare gives each job cores // --jobs threads, at least 1: numba's parallel loops and
the mujoco.batch pool), at the study's population sizes, on games that do not end (the evader 10
km away), after a warm-up; each figure is the best of two or three short runs, so a moment's load
from elsewhere does not count, but a machine busy throughout runs the study slower than said.

Schedule. Jobs run `workers` at a time in the order they are submitted, training before evaluation,
each to the first worker free (:func:`makespan`); more threads at once than cores slow each job down
in proportion (:func:`phase_seconds`). To that come WORKER_START_S per phase to start the pool's
processes (none with one worker, which runs the jobs in-process) and REPORT_S for the aggregation,
figures and report at the end. On Ray the jobs are reckoned `workers` at a time (the cores here
unless --jobs says otherwise), and Ray's own start is not counted.

Upper bound and estimate. The upper bound counts every game to its horizon (no game ends early).
Games end at capture, so the estimate plays PLAY_FRACTION of those plays: the share measured in
whole studies at that scale (see PLAY_FRACTION). In a `stepped` loop only the per-game part shrinks
(finished games cost nothing; the loop lasts until the longest game ends, taken as the horizon); the
stage 1 fit and the GA's operators always run in full.

The MuJoCo floor. :func:`mujoco_floor_seconds` is the time of the physics work's MuJoCo steps
alone (the estimate's plays, `substeps` steps each) at the open-loop ``mujoco.batch`` rate measured
here (:func:`_open_loop`: no controller, no Python between the steps, a constant steering), with
Q(lambda)'s one game on one core and all cores busy otherwise: a lower bound on MuJoCo's own time
for the estimate's plays (learners steer less steadily than that, which costs MuJoCo more), which
no schedule or Python can undercut on this machine with this model; only a cheaper model
(`pe-mujoco models`) or more cores can. A run whose games end sooner plays fewer steps:
`pe-mujoco bench --mode physics` also measures a real run's own steps and the time spent in
MuJoCo's calls (:class:`pe_mujoco.core.physics.StepCount`).

Checked against measurements here on the release before (2 cores, loaded by other work; phase 1 in
physics then costed as the batched game's loop at B = 1): one QLBGFC training at the paper
scale, kinematic, estimated 3.6 s against 3.5 s measured, the reward-based GA 17.0 s against 16.0 s;
QLBGFC at the quick scale in physics 4 min 18 s against 4 min 42 s.
"""
from __future__ import annotations

import dataclasses
import heapq
import math
import os
import time
from dataclasses import dataclass, field

import numpy as np

from ...core.config import MODES, RunConfig

PATHS = ("phase1", "fused", "stepped", "fit", "generation")
FUZZY_TECHNIQUES = ("reward_ga", "qlbgfc")       # their controllers are fuzzy: kinematic games of two of them are compiled

# The share of the upper bound's plays a study plays (games end at capture), per stage, measured by
# counting the plays of whole kinematic studies on this code (`compare --modes kinematic`, --horizon 60,
# every technique; quick: 3 seeds; paper: 2 seeds): the rollouts' plays over B x max_plays. Physics is
# taken to be the same game (it keeps the fidelity bounds of study/fidelity.py). The stage 1 fit and the GA operators always run in full.
PLAY_FRACTION = {
    "quick": {"phase1": 0.76, "stage1_select": 0.96, "stage2": 0.94, "stage2_select": 0.93, "reward_ga": 0.97,
              "reward_ga_select": 0.92, "eval": 0.68},
    "paper": {"phase1": 0.09, "stage1_select": 0.70, "stage2": 0.52, "stage2_select": 0.44, "reward_ga": 0.66,
              "reward_ga_select": 0.65, "eval": 0.61},
}
# Measured here (2 cores): starting a spawned pool's workers (interpreter, imports, the numba kernels
# loaded from the cache), per phase (training, evaluation); and the aggregation, paths, figures and
# report after the last job.
WORKER_START_S = 2.0
REPORT_S = 3.0
EVAL_GAMES = 25                  # compare.evaluation_starts(): the paper's start and 24 grid starts
FAR_START = (10_000.0, 0.0)      # calibration games do not end: the evader 10 km away (2e5 plays to close)
CALIBRATION_TARGET_S = 0.12      # seconds each timed measurement aims at


# --- the work -----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Block:
    """`batches` rollouts of `games` games of at most `plays` periods along one path (see the module
    doc); for `fit`, `games` controllers at `plays` states, `batches` times; for `generation`,
    `batches` generations of `games` chromosomes."""

    stage: str
    path: str
    mode: str
    batches: int
    games: int
    plays: int
    substeps: int = 0            # MuJoCo steps per play (physics), 0 in kinematic mode

    @property
    def game_plays(self) -> int:
        return self.batches * self.games * self.plays if self.path in ("phase1", "fused", "stepped") else 0

    @property
    def periods(self) -> int:
        """Iterations of the batched game's loop (stepped) or of the one-game loop (phase1)."""
        return self.batches * self.plays if self.path in ("phase1", "stepped") else 0

    @property
    def mujoco_steps(self) -> int:
        return self.game_plays * self.substeps

    @property
    def evaluations(self) -> int:
        """fit: controller evaluations (eq. 24) at the Q(lambda) states."""
        return self.batches * self.games * self.plays if self.path == "fit" else 0


def _substeps(config: RunConfig) -> int:
    return config.physics.substeps(config.game.control_period) if config.mode == "physics" else 0


def _rollout_path(mode: str) -> str:
    return "fused" if mode == "kinematic" else "stepped"


def _selection(stage: str, config: RunConfig, ga, ranked_rows: int | None) -> list[Block]:
    """The round robin on validation starts that picks the reported controller (GAConfig.select)."""
    from ...learn.coevolution import candidate_count
    if ga.select == "last":
        return []
    k = candidate_count(ga, [ga.population, ga.population], ranked_rows)
    return [Block(stage, _rollout_path(config.mode), config.mode, 1, k * k * ga.validation_starts, ga.plays,
                  _substeps(config))]


def _coevolution(stage: str, config: RunConfig, ga) -> list[Block]:
    from ...learn.coevolution import parents_kept
    mode, substeps = config.mode, _substeps(config)
    return [Block(stage, _rollout_path(mode), mode, ga.iterations, ga.population, ga.plays, substeps),
            Block(stage, "generation", mode, 2 * ga.iterations, ga.population, 0),
            *_selection(f"{stage}_select", config, ga, parents_kept(ga))]


def train_work(trainer: str, config: RunConfig) -> list[Block]:
    """The work of :func:`pe_mujoco.study.pipeline.driver.train` (trainer, config), at its upper bound."""
    from ...control.tabular import states_per_axis
    from ..pipeline import techniques as tech
    if trainer not in tech.TRAINERS:
        raise ValueError(f"technique to train must be one of {list(tech.TRAINERS)}, got {trainer!r}")
    mode, blocks = config.mode, []
    if trainer in ("qlambda", "qlbgfc"):
        q = config.qlambda
        blocks.append(Block("phase1", "phase1", mode, q.episodes, 1, q.max_plays, _substeps(config)))
    if trainer == "qlbgfc":
        s1 = config.stage1
        states = states_per_axis(config.qlambda) ** 2       # at most: the fit uses the visited states
        blocks += [Block("stage1", "fit", mode, 2 * (s1.iterations + 1), s1.population, states),   # + the first ranking
                   *_selection("stage1_select", config, s1, None),
                   *_coevolution("stage2", config, config.stage2)]
    if trainer == "reward_ga":
        blocks += _coevolution("reward_ga", config, config.reward_ga)
    return blocks


def eval_work(config: RunConfig, train_modes=MODES, techniques=("classical", "qlambda", "reward_ga", "qlbgfc")) -> list[Block]:
    """The work of :func:`pe_mujoco.study.studies.compare.eval_job`: every pair from the 25 starts for
    eval_plays periods, recorded (self-play: the batched game's loop), then the cross-play."""
    mode, horizon, substeps = config.mode, config.eval_plays, _substeps(config)
    train_modes, techniques = list(dict.fromkeys(train_modes)), list(techniques)
    self_play = sum(1 if t == "classical" else len(train_modes) for t in techniques)
    fused = sum(mode == "kinematic" and p in FUZZY_TECHNIQUES and e in FUZZY_TECHNIQUES for p in techniques for e in techniques)
    stepped = len(techniques) ** 2 - fused
    blocks = [Block("eval", "stepped", mode, self_play + stepped, EVAL_GAMES, horizon, substeps)]
    if fused:
        blocks.append(Block("eval", "fused", mode, fused, EVAL_GAMES, horizon, substeps))
    return blocks


def job_work(job) -> list[Block]:
    """The work of one of compare's jobs (see :func:`pe_mujoco.study.studies.compare.study_jobs`)."""
    name = job.function.rpartition(":")[2]
    config = RunConfig.from_dict(job.kwargs["config"])
    if name == "train_job":
        return train_work(job.kwargs["trainer"], config)
    if name == "eval_job":
        return eval_work(config, job.kwargs.get("train_modes", MODES), job.kwargs.get("techniques", ("classical",)))
    raise ValueError(f"no work model for job function {job.function!r}")


def job_label(job) -> str:
    """"train qlbgfc in physics", "evaluate in kinematic": what the job does, seed aside."""
    config = job.kwargs["config"]
    if job.function.endswith(":train_job"):
        return f"train {job.kwargs['trainer']} in {config['mode']}"
    return f"evaluate in {config['mode']}"


# --- the rates ----------------------------------------------------------------------------------------
@dataclass
class Rates:
    """Speeds measured on this machine (see :func:`calibrate`)."""

    threads: int                                     # threads per job they were measured with
    phase1_plays_per_s: dict = field(default_factory=dict)     # mode -> Q(lambda) plays/s (one game)
    episode_s: dict = field(default_factory=dict)              # mode -> Q(lambda) s per episode beyond its plays
    rollout_s: dict = field(default_factory=dict)              # mode -> s per batch of games beyond its plays (reset...)
    fused_game_plays_per_s: float = math.nan                   # compiled kinematic rollouts
    period_s: dict = field(default_factory=dict)               # mode -> stepped loop: s per period ...
    game_period_s: dict = field(default_factory=dict)          # mode -> ... + s per game in play
    fit_evaluations_per_s: float = math.nan                    # stage 1: controller x state evaluations
    generation_s_per_row: float = math.nan                     # GA operators per chromosome
    substeps: int = 0                                          # MuJoCo steps per play (physics)
    open_loop_steps_per_s: float = math.nan                    # mujoco.batch alone, `threads` threads (physics)
    seconds: float = 0.0                                       # the calibration took

    def mujoco_steps_per_s(self) -> float | None:
        b = self.game_period_s.get("physics")
        return self.substeps / b if b and self.substeps else None


def _best_rate(run, units_of, first: int, target_s: float = CALIBRATION_TARGET_S, repeats: int = 3) -> tuple[float, int]:
    """(units per second, n) of run(n): n grown from `first` until one run takes about target_s, then
    the best of `repeats` runs at that n (the least disturbed by whatever else runs here)."""
    n = first
    while True:
        start = time.perf_counter()
        result = run(n)
        elapsed = time.perf_counter() - start
        if elapsed >= target_s / 2 or n >= 10 ** 8:
            break
        n = int(n * min(16.0, max(2.0, target_s / max(elapsed, 1e-6))))
    best = units_of(result, n) / max(elapsed, 1e-9)
    for _ in range(repeats - 1):
        start = time.perf_counter()
        result = run(n)
        best = max(best, units_of(result, n) / max(time.perf_counter() - start, 1e-9))
    return best, n


def _best_seconds(run, repeats: int = 3) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return min(times)


def _far_players(game_config, population: int, seed: int = 1):
    from ...control.policies import random_fuzzy_players
    return random_fuzzy_players(game_config, population, seed)


def _batched(config: RunConfig, mode: str, batch: int, plays: int, repeats: int) -> tuple[float, float, float]:
    """(s per period of the batched game's loop, s of that loop's call beyond its periods (the reset),
    s of one play as the GA calls it: compiled in kinematic mode) for `batch` fuzzy games in play."""
    from ...control.rollout import play_games
    from ...core.game import BatchedGame
    game = BatchedGame(config.game, batch, mode, config.physics)
    try:
        pursuer, evader = _far_players(config.game, batch)
        play_games(game, pursuer, evader, FAR_START, 1, fused=False)                 # warm-up
        many, one = (_best_seconds(lambda n=n: play_games(game, pursuer, evader, FAR_START, n, fused=False), repeats)
                     for n in (plays, 1))
        period = max(many - one, 1e-12) / (plays - 1)
        call = _best_seconds(lambda: play_games(game, pursuer, evader, FAR_START, 1), repeats)
        return period, max(0.0, one - period), call
    finally:
        game.close()


def _open_loop(config: RunConfig, worlds: int, substeps: int, periods: int = 10) -> float:
    """MuJoCo steps per second of `worlds` worlds of the config's scene stepped open-loop by
    mujoco.batch on config.physics.threads threads, best of three: the cars at rest with ctrl 0,
    which steps at the rate of cars driving at a constant steering (measured alike here); a
    controller's changing steering makes MuJoCo's solver work more, so this is the cheap end."""
    from mujoco import batch as mujoco_batch

    from ...core.scene import compile_model
    batch = mujoco_batch.Batch(compile_model(config.physics, config.game), nsim=worlds, nthread=config.physics.threads)
    batch.step(nstep=substeps)                                                      # warm-up
    seconds = _best_seconds(lambda: [batch.step(nstep=substeps) for _ in range(periods)])
    return worlds * periods * substeps / seconds


def _phase1(config: RunConfig, plays: int = 20_000, episodes: int = 100) -> tuple[float, float]:
    """(plays per second, seconds per episode beyond its plays) of Q(lambda)'s episodes in
    config.mode (compiled in kinematic mode, the plain loop in physics): episodes that do not end
    (the evader 10 km away), and episodes captured at their start."""
    from ...learn import qlambda
    q, game = config.qlambda, config.game
    far = dataclasses.replace(game, train_start_distance=(FAR_START[0], FAR_START[0]))
    near = dataclasses.replace(game, train_start_distance=(game.capture_radius / 2, game.capture_radius / 2))

    def run(game_config, episodes, max_plays):
        return qlambda.train(game_config, dataclasses.replace(q, episodes=episodes, max_plays=max_plays),
                             np.random.default_rng(0), mode=config.mode, physics=config.physics)
    run(far, 1, 2)                                                                  # warm-up (numba)
    # an episode 10 km from capture plays every one of its max_plays; the game's construction cancels out
    short, long = (_best_seconds(lambda n=n: run(far, 1, n)) for n in (plays, 2 * plays))
    per_play = max(long - short, 1e-12) / plays
    per_episode = max(0.0, (_best_seconds(lambda: run(near, 1 + episodes, q.max_plays))
                            - _best_seconds(lambda: run(near, 1, q.max_plays))) / episodes)
    return 1.0 / per_play, per_episode


def calibrate(config: RunConfig, modes=MODES, *, threads: int = 1) -> Rates:
    """Measure the rates of the module doc for `config`'s sizes, with `threads` threads (numba's
    parallel loops and the mujoco.batch pool), in the modes listed; about a second in kinematic
    mode, a few more in physics. Each figure is the best of three short runs after a warm-up."""
    import numba

    from ...control.rollout import play_games
    from ...control.tabular import action_values, state_centers
    from ...core.config import with_overrides
    from ...core.game import BatchedGame
    from ...learn import qlbgfc
    from ...learn.ga import next_generation
    start_all = time.perf_counter()
    modes = list(dict.fromkeys(modes))
    threads = max(1, int(threads))
    rates = Rates(threads=threads)
    population = max(config.stage2.population, config.reward_ga.population, 4 * threads)
    before = numba.get_num_threads()
    numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    try:
        for mode in modes:
            base = with_overrides(config, {"mode": mode, "physics.threads": threads})
            physics = mode == "physics"
            # the batched game's loop at one game and at a population: s = period + games x per game
            one, _, _ = _batched(base, mode, 1, 10, 3)
            many, _, call = _batched(base, mode, population, 4 if physics else 40, 2 if physics else 3)
            per_game = max(0.0, (many - one) / (population - 1))
            rates.period_s[mode], rates.game_period_s[mode] = max(0.0, one - per_game), per_game
            rates.rollout_s[mode] = max(0.0, call - (many if physics else 0.0))
            if physics:      # phase 1: Q(lambda)'s own loop over one game (its steering, its table updates)
                rates.phase1_plays_per_s[mode], rates.episode_s[mode] = _phase1(base, plays=500, episodes=20)
                rates.substeps = base.physics.substeps(base.game.control_period)
                rates.open_loop_steps_per_s = _open_loop(base, population, rates.substeps)
            else:
                rates.phase1_plays_per_s[mode], rates.episode_s[mode] = _phase1(base)
        if "kinematic" in modes:
            game = BatchedGame(config.game, population, "kinematic")
            pursuer, evader = _far_players(config.game, population)
            play_games(game, pursuer, evader, FAR_START, 2)                               # warm-up
            rates.fused_game_plays_per_s, _ = _best_rate(lambda n: play_games(game, pursuer, evader, FAR_START, n),
                                                         lambda r, n: int(r.plays.sum()), 20)
            game.close()
        # stage 1's fit (qlbgfc.stage1 without the selection) on tables with every state visited
        s1 = dataclasses.replace(config.stage1, select="last")
        states = state_centers(config.qlambda)
        tables = [{"states": states, "visited": np.ones(len(states), dtype=bool),
                   "action": np.resize(action_values(limit, config.qlambda.action_step), len(states))}
                  for limit in config.game.steer_limits]
        qlbgfc.stage1(tables, config.game, dataclasses.replace(s1, iterations=1), np.random.default_rng(0))  # warm-up
        rates.fit_evaluations_per_s, _ = _best_rate(
            lambda n: qlbgfc.stage1(tables, config.game, dataclasses.replace(s1, iterations=n), np.random.default_rng(0)),
            lambda r, n: 2 * (n + 1) * s1.population * len(states), 2)
        rng = np.random.default_rng(0)
        rows = _far_players(config.game, population)[0].params
        low, high = rows.min(axis=0), rows.max(axis=0) + 1e-9
        score = rng.random(population)
        per_generation, _ = _best_rate(
            lambda n: [next_generation(rng, rows, score, minimize=True, config=config.stage2, low=low, high=high)
                       for _ in range(n)], lambda r, n: n, 4)
        rates.generation_s_per_row = 1.0 / (per_generation * population)
    finally:
        numba.set_num_threads(before)
    rates.seconds = time.perf_counter() - start_all
    return rates


# --- costs and the schedule ---------------------------------------------------------------------------
def block_seconds(block: Block, rates: Rates, fraction: float = 1.0) -> float:
    """Seconds of one block at `rates`, with `fraction` of its plays played (1: the upper bound)."""
    if block.path == "phase1":
        return block.batches * rates.episode_s[block.mode] + block.game_plays * fraction / rates.phase1_plays_per_s[block.mode]
    if block.path == "fused":
        return block.batches * rates.rollout_s[block.mode] + block.game_plays * fraction / rates.fused_game_plays_per_s
    if block.path == "stepped":
        return (block.batches * rates.rollout_s[block.mode] + block.periods * rates.period_s[block.mode]
                + block.game_plays * fraction * rates.game_period_s[block.mode])
    if block.path == "fit":
        return block.evaluations / rates.fit_evaluations_per_s
    if block.path == "generation":
        return block.batches * block.games * rates.generation_s_per_row
    raise ValueError(f"unknown path {block.path!r}; known: {list(PATHS)}")


def mujoco_floor_seconds(blocks: list[Block], rates: Rates, fractions: dict | None = None, *, cores: int | None = None) -> float:
    """The MuJoCo floor of `blocks` (see the module doc): their MuJoCo steps (the estimate's with
    `fractions`, else the upper bound's) at the open-loop rate, per core times `cores` (default
    the rate's threads), Q(lambda)'s sequential game on one core. 0 without physics work, NaN with
    physics work but no open-loop rate measured."""
    single = batched = 0.0
    for block in blocks:
        steps = block.mujoco_steps * (1.0 if fractions is None else fraction_of(block, fractions))
        if block.path == "phase1":
            single += steps
        else:
            batched += steps
    return steps_seconds(single, batched, rates, cores=cores) if single or batched else 0.0


def steps_seconds(single: float, batched: float, rates: Rates, *, cores: int | None = None) -> float:
    """Seconds of `single` MuJoCo steps of one world (sequential, on one core) and `batched` ones
    (shared over `cores`, default the rate's threads) at the open-loop rate of `rates`."""
    per_core = rates.open_loop_steps_per_s / max(1, rates.threads)
    return single / per_core + batched / (per_core * max(1, cores or rates.threads))


def study_floor_seconds(jobs: list[list[Block]], rates: Rates, fractions: dict, *, cores: int, threads: int) -> float:
    """The MuJoCo floor of a study's jobs (each a list of blocks) on `cores` cores, each job on
    `threads`: their steps shared out over every core, and no less than the slowest job alone."""
    if not jobs or not math.isfinite(rates.open_loop_steps_per_s):
        return 0.0
    core_seconds = sum(mujoco_floor_seconds(blocks, rates, fractions, cores=1) for blocks in jobs)
    slowest = max(mujoco_floor_seconds(blocks, rates, fractions, cores=threads) for blocks in jobs)
    return max(core_seconds / max(1, cores), slowest)


def fraction_of(block: Block, fractions: dict) -> float:
    if block.path in ("fit", "generation"):
        return 1.0
    return float(fractions.get(block.stage, 1.0))


def work_seconds(blocks: list[Block], rates: Rates, fractions: dict | None = None) -> float:
    """Seconds of a job's blocks: the upper bound without `fractions`, else the estimate."""
    return sum(block_seconds(b, rates, 1.0 if fractions is None else fraction_of(b, fractions)) for b in blocks)


def makespan(durations, workers: int) -> float:
    """Wall time of jobs of these durations taken in order by `workers` parallel workers, each job
    going to the first worker free (as the local pool and Ray hand them out)."""
    durations = list(durations)
    if not durations:
        return 0.0
    free = [0.0] * max(1, min(int(workers), len(durations)))
    for duration in durations:
        heapq.heapreplace(free, free[0] + duration)
    return max(free)


def format_duration(seconds: float) -> str:
    """"45 s", "12 min 30 s", "1 h 40 min", "3 d 4 h"; two units at most, rounded."""
    if not math.isfinite(seconds):
        return "unknown"
    seconds = max(0.0, seconds)
    if seconds < 60:
        return f"{seconds:.0f} s" if seconds >= 10 else f"{seconds:.1f} s"
    if seconds < 3600:
        minutes, rest = divmod(int(round(seconds / 10.0) * 10), 60)
        return f"{minutes} min" + (f" {rest} s" if rest else "")
    if seconds < 86400:
        hours, minutes = divmod(int(round(seconds / 600.0) * 10), 60)
        return f"{hours} h" + (f" {minutes} min" if minutes else "")
    days, hours = divmod(int(round(seconds / 3600.0)), 24)
    return f"{days} d" + (f" {hours} h" if hours else "")


def _threads(count: int) -> str:
    return f"{count} thread" + ("" if count == 1 else "s")


def _count(value: float) -> str:
    for scale, suffix in ((1e12, " T"), (1e9, " G"), (1e6, " M"), (1e3, " k")):
        if value >= scale:
            return f"{value / scale:.3g}{suffix}"
    return f"{value:.0f}"


@dataclass
class JobEstimate:
    name: str
    label: str
    blocks: list
    expected_s: float
    upper_s: float
    done: bool = False


@dataclass
class Estimate:
    """A study's estimated wall time; see the module doc."""

    jobs: list                       # JobEstimate per job, training first, in submission order
    train_jobs: int
    workers: int
    cores: int
    threads: int
    backend: str
    rates: Rates
    fractions: dict
    scale: str
    expected_s: float = 0.0
    upper_s: float = 0.0
    address: str | None = None
    floor_s: float = 0.0             # the MuJoCo floor of the pending jobs (0 without physics)

    @property
    def pending(self) -> list:
        return [job for job in self.jobs if not job.done]

    def line(self) -> str:
        """The one line: the estimate, its upper bound, what it covers and where the rates come from."""
        total, pending = len(self.jobs), len(self.pending)
        finished = total - pending
        scope = (f"{total} jobs ({self.train_jobs} training, {total - self.train_jobs} evaluation)" if not finished else
                 f"the {pending} of {total} jobs not finished ({finished} are)")
        where = (f"{min(self.workers, max(1, pending))} at a time on {self.cores} cores, {_threads(self.threads)} each"
                 if self.backend == "local" else
                 f"on Ray{f' at {self.address}' if self.address else ''}, reckoned {self.workers} at a time")
        floor = f"; MuJoCo alone needs {format_duration(self.floor_s)} here" if self.floor_s > 0 else ""
        return (f"estimated {format_duration(self.expected_s)} (upper bound {format_duration(self.upper_s)} if no game "
                f"ends early) for {scope}, {where}{floor}; rates measured here in {self.rates.seconds:.1f} s")

    def lines(self) -> list[str]:
        """line(), then the work (upper bound), the rates, the play fractions and the time per kind of job."""
        blocks = [b for job in self.pending for b in job.blocks]

        def plays(stages, path=None):
            return sum(b.game_plays for b in blocks if b.stage in stages and (path is None or b.path == path))
        ga = plays(("stage2", "reward_ga"))
        selection = plays(("stage1_select", "stage2_select", "reward_ga_select"))
        work = [f"Q(lambda) {_count(plays(('phase1',)))} plays, one game at a time",
                f"GA {_count(ga)} game-plays", f"selection on validation starts {_count(selection)} game-plays",
                f"evaluation {_count(plays(('eval',)))} game-plays",
                f"stage 1 fits {_count(sum(b.evaluations for b in blocks))} controller evaluations"]
        steps = sum(b.mujoco_steps for b in blocks)
        if steps:
            work.append(f"physics {_count(steps)} MuJoCo steps ({self.rates.substeps} a play)")
        if steps and self.floor_s > 0:
            work.append(f"MuJoCo floor {format_duration(self.floor_s)}: the estimate's MuJoCo steps at the open-loop "
                        f"mujoco.batch rate ({_count(self.rates.open_loop_steps_per_s)} steps/s on "
                        f"{_threads(self.rates.threads)}) on all {self.cores} cores, Q(lambda) on one")
        r = self.rates
        measured = [f"Q(lambda) {', '.join(f'{_count(v)} plays/s ({m})' for m, v in r.phase1_plays_per_s.items())}"]
        if math.isfinite(r.fused_game_plays_per_s):
            measured.append(f"compiled kinematic games {_count(r.fused_game_plays_per_s)} game-plays/s")
        for mode in r.period_s:
            text = (f"the batched game's loop ({mode}) {r.period_s[mode] * 1e6:,.0f} us a period + "
                    f"{r.game_period_s[mode] * 1e6:,.1f} us a game")
            if mode == "physics" and r.mujoco_steps_per_s():
                text += f" = {_count(r.mujoco_steps_per_s())} MuJoCo steps/s"
            measured.append(text)
        measured.append(f"stage 1 fit {_count(r.fit_evaluations_per_s)} evaluations/s")
        shares = ", ".join(f"{stage} {share:.0%}" for stage, share in self.fractions.items())
        kinds: dict[str, list] = {}
        for job in self.pending:
            kinds.setdefault(job.label, []).append(job)
        per_job = "; ".join(f"{label} x{len(group)}: {format_duration(group[0].expected_s)} each (upper bound "
                            f"{format_duration(group[0].upper_s)})" for label, group in kinds.items())
        overhead = [f"{REPORT_S:g} s for the report and figures"]
        if self.backend == "local" and self.workers > 1:
            overhead.insert(0, f"{WORKER_START_S:g} s per phase to start the pool's workers")
        return [self.line(),
                "work (upper bound): " + "; ".join(work),
                f"rates measured here ({_threads(r.threads)} a job): " + "; ".join(measured),
                f"games end at capture; the estimate plays this share of the upper bound's plays (PLAY_FRACTION"
                f"['{self.scale}'] in pe_mujoco/study/bench/estimate.py, measured in whole kinematic studies): {shares}",
                f"per job: {per_job or 'none left'}; plus " + " and ".join(overhead)]

    def to_dict(self) -> dict:
        return {"expected_s": self.expected_s, "upper_s": self.upper_s, "floor_s": self.floor_s, "workers": self.workers,
                "cores": self.cores,
                "threads": self.threads, "backend": self.backend, "scale": self.scale, "fractions": dict(self.fractions),
                "rates": dataclasses.asdict(self.rates),
                "jobs": [{"name": j.name, "label": j.label, "expected_s": j.expected_s, "upper_s": j.upper_s,
                          "done": j.done} for j in self.jobs]}


def phase_seconds(durations, *, workers: int, cores: int, threads: int, pool: bool) -> float:
    """One phase (training or evaluation): the makespan of its jobs, each slowed down in proportion
    when more threads run at once than there are cores, plus the pool's start."""
    durations = list(durations)
    if not durations:
        return 0.0
    running = min(workers, len(durations))
    slowdown = max(1.0, running * threads / max(1, cores))
    start = WORKER_START_S if pool and running > 1 else 0.0
    return start + makespan([d * slowdown for d in durations], running)


def study_estimate(train, evaluate, *, workers: int, threads: int, cores: int | None = None, backend: str = "local",
                   address: str | None = None, out=None, rates: Rates | None = None,
                   fractions: dict | None = None) -> Estimate:
    """The estimate for compare's jobs `train` and `evaluate` (lists of jobs.Job) run on `workers`
    parallel workers with `threads` threads each. out: the study folder, whose finished jobs cost
    nothing (a resume); rates: measured ones (default: :func:`calibrate` now, on the first job's
    configuration); fractions: the share of plays played per stage (default PLAY_FRACTION of the
    jobs' scale)."""
    from ..runs import jobs as job_runner
    cores = cores or os.cpu_count() or 1
    every = list(train) + list(evaluate)
    if not every:
        raise ValueError("a study has at least one job")
    configs = [RunConfig.from_dict(job.kwargs["config"]) for job in every]
    scale = configs[0].scale
    if rates is None:
        rates = calibrate(configs[0], sorted({c.mode for c in configs}, key=MODES.index), threads=threads)
    fractions = dict(PLAY_FRACTION.get(scale, PLAY_FRACTION["paper"]) if fractions is None else fractions)
    estimates = []
    for job in every:
        blocks = job_work(job)
        done = out is not None and job_runner.is_done(out, job)
        estimates.append(JobEstimate(job.name, job_label(job), blocks, work_seconds(blocks, rates, fractions),
                                     work_seconds(blocks, rates), done))
    pool = backend == "local" and workers > 1
    totals = []
    for use in ("expected_s", "upper_s"):
        total = REPORT_S
        for phase in (estimates[:len(train)], estimates[len(train):]):
            total += phase_seconds([getattr(j, use) for j in phase if not j.done], workers=workers, cores=cores,
                                   threads=threads, pool=pool)
        totals.append(total)
    return Estimate(estimates, len(train), workers, cores, threads, backend, rates, fractions, scale, totals[0], totals[1],
                    address, study_floor_seconds([j.blocks for j in estimates if not j.done], rates, fractions,
                                                 cores=cores, threads=threads))


__all__ = ["Block", "Estimate", "FUZZY_TECHNIQUES", "JobEstimate", "PATHS", "PLAY_FRACTION", "REPORT_S", "Rates",
           "WORKER_START_S", "block_seconds", "calibrate", "eval_work", "format_duration", "job_label", "job_work",
           "makespan", "mujoco_floor_seconds", "phase_seconds", "study_estimate", "steps_seconds", "study_floor_seconds",
           "train_work",
           "work_seconds"]
