"""The vector environments timed against B (issue 25): env-steps/s of
:class:`pe_mujoco.vector.ChaseVectorEnv` (one BatchedGame of B games, the classical opponent
included, finished games restarted in place), against the two things a user could use instead:

* ``make_vec``: ``gymnasium.make_vec(id, num_envs=B, vectorization_mode="sync")``, B copies of
  the single Gymnasium env stepped one at a time in one process (the ratio is what a user gains);
* ``open_loop`` (physics): the same B worlds stepped by ``mujoco.batch`` with no controller and
  no game (``Batch.step(nstep=substeps)`` per period): MuJoCo's own limit on this machine, two ways:
  ``replay``, the servo targets the vector env applied in each period of an untimed pass of the
  same actions, replayed from that pass's first state (the same MuJoCo work: the share left is
  what the game, the controllers and the env cost on top of MuJoCo), and ``constant``, the
  targets of the moment held (cars driving steady circles, which MuJoCo's solver settles
  faster than steering that changes every period).

Every figure of one B is measured in the same run, in `rounds` rounds that take turns, and
reported as the median over the rounds; a ratio is the median of its per-round ratios. The
learner's actions are made before the clock starts (:func:`_actions`: by default the classical
pursuer's smooth steering); the games start at random (seeded) and run to capture or their 60 s
time limit, so some restart during the timing, as in training.
"""
from __future__ import annotations

import time

import numpy as np

from .open_loop import record_controls, replay_timer

KINEMATIC_SIZES = (1, 16, 256, 4096)
PHYSICS_SIZES = (1, 16, 64, 256)
MAKE_VEC_MAX = {"kinematic": 256, "physics": 64}     # B copies of the single env cost B dm_control envs to build
ENV_ID = "pe_mujoco/PursuerChase-v0"


def _median(values) -> float:
    return float(np.median(np.asarray(values, dtype=float)))


STEERINGS = ("classical", "random")


def _actions(vector, steps: int, steering: str, seed: int = 0) -> np.ndarray:
    """(steps, B, 1) the learner's (pursuer's) actions: "classical" replays the classical pursuer's
    steering of a kinematic game (:func:`pe_mujoco.study.bench.envs._actions`: smooth, as a played
    game; the same in every game), "random" draws them uniformly within the limits (bang-bang:
    MuJoCo's solver works harder)."""
    space = vector.action_space
    if steering == "random":
        return np.random.default_rng(seed).uniform(space.low, space.high, (steps, *space.shape)).astype(space.dtype)
    from .envs import _actions as played
    pursuer = played(steps, vector.unwrapped.game_config, "classical")[:, 0]
    return np.broadcast_to(pursuer[:, None, None], (steps, *space.shape)).astype(space.dtype)


def _time_steps(env, actions: np.ndarray) -> float:
    step = env.step
    start = time.perf_counter()
    for action in actions:
        step(action)
    return time.perf_counter() - start


def _open_loop(vector, steps: int):
    """A timer of `steps` periods of the vector env's own worlds stepped open-loop by mujoco.batch:
    a Batch of the same model and thread count, started from the worlds' state and servo
    targets now (cars driving), held constant."""
    import mujoco
    from mujoco import batch as mujoco_batch
    simulator = vector.game.simulator
    threads = getattr(simulator, "threads", 1)
    worlds = mujoco_batch.Batch(simulator.model, nsim=vector.num_envs, nthread=threads)
    if hasattr(simulator, "worlds"):
        worlds.state[:] = simulator.worlds.state
        worlds.bind("ctrl")[:] = simulator.worlds.bind("ctrl")
    else:                                   # B = 1: the game's one MjData
        state = np.empty(mujoco.mj_stateSize(simulator.model, mujoco.mjtState.mjSTATE_INTEGRATION))
        mujoco.mj_getState(simulator.model, simulator.data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
        worlds.state[:] = state
        worlds.bind("ctrl")[:] = simulator.data.ctrl
    worlds.forward()
    substeps = simulator.substeps

    def run() -> float:
        start = time.perf_counter()
        for _ in range(steps):
            worlds.step(nstep=substeps)
        return time.perf_counter() - start
    return run, substeps, threads


def size_rates(mode: str, num_envs: int, *, steps: int, rounds: int, make_vec: bool, physics=None,
               steering: str = "classical") -> dict:
    """Env-steps/s of the vector env at B = num_envs (and of make_vec / open-loop mujoco.batch
    beside it), medians of alternating rounds."""
    import gymnasium

    from ...envs import gym as _gym  # noqa: F401  (registers the ids and their vector entry point)
    options = {"mode": mode} if physics is None else {"mode": mode, "physics": physics}
    vector = gymnasium.make_vec(ENV_ID, num_envs=num_envs, vectorization_mode="vector_entry_point", **options)
    actions = _actions(vector, steps, steering)
    vector.reset(seed=0)
    _time_steps(vector, actions[:3])                                   # warm-up (numba kernels, thread pool)
    timers = {"vector": lambda: _time_steps(vector, actions)}
    closers = [vector.close]
    out = {"num_envs": num_envs, "mode": mode, "steering": steering}
    if make_vec:
        sync = gymnasium.make_vec(ENV_ID, num_envs=num_envs, vectorization_mode="sync", **options)
        sync.reset(seed=0)
        _time_steps(sync, actions[:3])
        timers["make_vec"] = lambda: _time_steps(sync, actions)
        closers.append(sync.close)
    if mode == "physics":
        simulator = vector.unwrapped.game.simulator
        timers["open_loop"], substeps, threads = _open_loop(vector.unwrapped, steps)
        if hasattr(simulator, "worlds"):                          # B = 1 steps one MjData: no Batch to record
            timers["replay"] = replay_timer(simulator, record_controls(simulator, lambda: _time_steps(vector, actions)))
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
    for reference in ("open_loop", "replay"):
        if reference in seconds:
            out[f"over_{reference}"] = _median([o / v for v, o in zip(seconds["vector"], seconds[reference])])
    return out


def vector_rates(*, kinematic_sizes=KINEMATIC_SIZES, physics_sizes=PHYSICS_SIZES, steps: int = 50, rounds: int = 3,
                 physics=None, steering: str = "classical", log=None) -> list[dict]:
    """:func:`size_rates` for each B of each mode; make_vec beside it up to MAKE_VEC_MAX[mode]."""
    rows = []
    for mode, sizes in (("kinematic", kinematic_sizes), ("physics", physics_sizes)):
        measured = None                   # the largest B's make_vec row: its rate does not grow with B
        for num_envs in sorted(sizes):
            if log:
                log(f"vector bench: {mode}, B = {num_envs}")
            row = size_rates(mode, num_envs, steps=steps, rounds=rounds, physics=physics, steering=steering,
                             make_vec=num_envs <= MAKE_VEC_MAX[mode])
            if "make_vec_steps_per_s" in row:
                measured = row
            elif measured is not None:    # B copies stepped one at a time: make_vec's env-steps/s at a smaller B
                row["over_make_vec_at"] = measured["num_envs"]
                row["over_make_vec"] = row["vector_steps_per_s"] / measured["make_vec_steps_per_s"]
            rows.append(row)
    return rows


def _times(ratio: float) -> str:
    return f"{ratio:.2f}x" if ratio < 10 else f"{ratio:,.0f}x"


def format_vector_rates(rows: list[dict]) -> str:
    """A markdown table: mode, B, env-steps/s, make_vec's and the ratio, open-loop mujoco.batch and the share."""
    import mujoco
    steering = rows[0]["steering"] if rows else "classical"
    lines = [f"vector environments (pe_mujoco.vector.ChaseVectorEnv, classical opponent, {steering} learner steering), "
             f"MuJoCo {mujoco.__version__}, medians of alternating rounds:",
             "| mode | B | env-steps/s | make_vec (sync) env-steps/s | gain | open-loop mujoco.batch, the same controls "
             "replayed | of it | open loop, constant controls | of it |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for row in rows:
        if "make_vec_steps_per_s" in row:
            make_vec = f"{row['make_vec_steps_per_s']:,.0f} | {_times(row['over_make_vec'])}"
        elif "over_make_vec" in row:
            make_vec = f"(as at B = {row['over_make_vec_at']}) | ~{_times(row['over_make_vec'])}"
        else:
            make_vec = "not measured | -"
        open_loop = " | ".join(f"{row[f'{name}_steps_per_s']:,.0f} | {row[f'over_{name}']:.0%}" if f"over_{name}" in row
                               else "- | -" for name in ("replay", "open_loop"))
        lines.append(f"| {row['mode']} | {row['num_envs']} | {row['vector_steps_per_s']:,.0f} | {make_vec} | {open_loop} |")
    threads = {row["threads"] for row in rows if "threads" in row}
    if threads:
        lines.append(f"(physics: {', '.join(map(str, sorted(threads)))} thread(s), "
                     f"{rows[-1]['substeps']} MuJoCo substeps a period)")
    return "\n".join(lines)
