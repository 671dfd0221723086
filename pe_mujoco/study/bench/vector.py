"""The vector environments timed against B (issue 25): env-steps/s of
:class:`pe_mujoco.vector.ChaseVectorEnv` (one BatchedGame of B games, the classical opponent
included, finished games restarted in place), against the two things a user could use instead:

* ``make_vec``: ``gymnasium.make_vec(id, num_envs=B, vectorization_mode="sync")``, B copies of
  the single Gymnasium env stepped one at a time in one process (the ratio is what a user gains);
* ``open_loop`` (physics): the same B worlds stepped by ``mujoco.batch`` with no controller and
  no game (``Batch.step(nstep=substeps)`` per period): MuJoCo's own limit on this machine.

Every figure of one B is measured in the same run, in `rounds` rounds that take turns, and
reported as the median over the rounds; a ratio is the median of its per-round ratios. The
learner's actions are drawn uniformly within its limits (one (B, 1) array per step, drawn
before the clock starts); the games start at random (seeded) and run their 60 s time limit,
so some restart during the timing, as in training.
"""
from __future__ import annotations

import time

import numpy as np

KINEMATIC_SIZES = (1, 16, 256, 4096)
PHYSICS_SIZES = (1, 16, 64, 256)
MAKE_VEC_MAX = {"kinematic": 256, "physics": 64}     # B copies of the single env cost B dm_control envs to build
ENV_ID = "pe_mujoco/PursuerChase-v0"


def _median(values) -> float:
    return float(np.median(np.asarray(values, dtype=float)))


def _actions(space, steps: int, seed: int = 0) -> np.ndarray:
    low, high = space.low, space.high
    return np.random.default_rng(seed).uniform(low, high, (steps, *low.shape)).astype(space.dtype)


def _time_steps(env, actions: np.ndarray) -> float:
    step = env.step
    start = time.perf_counter()
    for action in actions:
        step(action)
    return time.perf_counter() - start


def _open_loop(vector, steps: int):
    """A timer of `steps` periods of the vector env's own worlds (model) stepped open-loop by mujoco.batch."""
    from mujoco import batch as mujoco_batch
    simulator = vector.game.simulator
    worlds = mujoco_batch.Batch(simulator.model, nsim=vector.num_envs, nthread=simulator.threads)
    substeps = simulator.substeps
    worlds.step(nstep=substeps)                                       # warm-up

    def run() -> float:
        start = time.perf_counter()
        for _ in range(steps):
            worlds.step(nstep=substeps)
        return time.perf_counter() - start
    return run, substeps, simulator.threads


def size_rates(mode: str, num_envs: int, *, steps: int, rounds: int, make_vec: bool, physics=None) -> dict:
    """Env-steps/s of the vector env at B = num_envs (and of make_vec / open-loop mujoco.batch
    beside it), medians of alternating rounds."""
    import gymnasium

    from ...envs import gym as _gym  # noqa: F401  (registers the ids and their vector entry point)
    options = {"mode": mode} if physics is None else {"mode": mode, "physics": physics}
    vector = gymnasium.make_vec(ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point", **options)
    actions = _actions(vector.action_space, steps)
    vector.reset(seed=0)
    _time_steps(vector, actions[:3])                                   # warm-up (numba kernels, thread pool)
    timers = {"vector": lambda: _time_steps(vector, actions)}
    closers = [vector.close]
    out = {"num_envs": num_envs, "mode": mode}
    if make_vec:
        sync = gymnasium.make_vec(ENV_ID, num_envs=num_envs, vectorization_mode="sync", **options)
        sync.reset(seed=0)
        _time_steps(sync, actions[:3])
        timers["make_vec"] = lambda: _time_steps(sync, actions)
        closers.append(sync.close)
    if mode == "physics":
        open_loop, substeps, threads = _open_loop(vector.unwrapped, steps)
        timers["open_loop"] = open_loop
        out.update(substeps=substeps, threads=threads)
    seconds = {name: [] for name in timers}
    try:
        for round_ in range(rounds):
            names = list(timers)
            names = names[round_ % len(names):] + names[:round_ % len(names)]      # the order rotates
            for name in names:
                seconds[name].append(timers[name]())
    finally:
        for close in closers:
            close()
    for name, values in seconds.items():
        out[f"{name}_steps_per_s"] = num_envs * steps / _median(values)
    if "make_vec" in seconds:
        out["over_make_vec"] = _median([m / v for v, m in zip(seconds["vector"], seconds["make_vec"])])
    if "open_loop" in seconds:
        out["over_open_loop"] = _median([o / v for v, o in zip(seconds["vector"], seconds["open_loop"])])
    return out


def vector_rates(*, kinematic_sizes=KINEMATIC_SIZES, physics_sizes=PHYSICS_SIZES, steps: int = 50, rounds: int = 3,
                 physics=None, log=None) -> list[dict]:
    """:func:`size_rates` for each B of each mode; make_vec beside it up to MAKE_VEC_MAX[mode]."""
    rows = []
    for mode, sizes in (("kinematic", kinematic_sizes), ("physics", physics_sizes)):
        for num_envs in sizes:
            if log:
                log(f"vector bench: {mode}, B = {num_envs}")
            rows.append(size_rates(mode, num_envs, steps=steps, rounds=rounds, physics=physics,
                                   make_vec=num_envs <= MAKE_VEC_MAX[mode]))
    return rows


def format_vector_rates(rows: list[dict]) -> str:
    """A markdown table: mode, B, env-steps/s, make_vec's and the ratio, open-loop mujoco.batch and the share."""
    import mujoco
    lines = [f"vector environments (pe_mujoco.vector.ChaseVectorEnv, classical opponent), MuJoCo {mujoco.__version__}, "
             "medians of alternating rounds:",
             "| mode | B | env-steps/s | make_vec (sync) env-steps/s | gain | open-loop mujoco.batch env-steps/s | "
             "of open loop |", "|---|---:|---:|---:|---:|---:|---:|"]
    for row in rows:
        make_vec = (f"{row['make_vec_steps_per_s']:,.0f} | {row['over_make_vec']:.0f}x" if "over_make_vec" in row
                    else "not measured | -")
        open_loop = (f"{row['open_loop_steps_per_s']:,.0f} | {row['over_open_loop']:.0%}" if "over_open_loop" in row
                     else "- | -")
        lines.append(f"| {row['mode']} | {row['num_envs']} | {row['vector_steps_per_s']:,.0f} | {make_vec} | {open_loop} |")
    threads = {row["threads"] for row in rows if "threads" in row}
    if threads:
        lines.append(f"(physics: {', '.join(map(str, sorted(threads)))} thread(s), "
                     f"{rows[-1]['substeps']} MuJoCo substeps a period)")
    return "\n".join(lines)
