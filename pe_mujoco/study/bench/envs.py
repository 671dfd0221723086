"""The single environments timed against their limits (issue 14): the dm_control chase in each
mode, its physics against the bare MuJoCo steps of its own model, and the Gymnasium and
PettingZoo adapters against the dm_control env underneath them.

Every figure of one mode is measured in the same run, in `rounds` rounds that take turns (the
order rotates from round to round), and reported as the median over the rounds; a ratio is the
median of its per-round ratios, so both sides of it saw the same machine.

* ``limit``: one control period of bare MuJoCo, ``mujoco.mj_step(model, data, substeps)`` on a
  copy of the env's own model and state (``substeps`` = the simulator's, from the model's
  timestep) with the servo targets the env sets for the same steering: no Python between the
  substeps. Physics mode only.
* ``env``: ``env.step`` of the two-agent dm_control env (:func:`pe_mujoco.envs.chase.load`).
* ``gym``: ``step`` of ``gymnasium.make("pe_mujoco/PursuerChase-v0")`` (wrappers included), which
  also runs the classical evader; its baseline ``gym_baseline`` is the dm env's step plus the same
  opponent call on the game's observation.
* ``pettingzoo_parallel``: ``parallel_env().step`` with the same actions as ``env``.
* ``pettingzoo_aec``: two ``env().step`` calls (pursuer, then evader) per period.

Overheads are ``adapter time / baseline time - 1`` (0.10 = the adapter costs 10 % on top).
The games start far apart (no capture within the steps) and every workload takes the same
open-loop steering: by default both robots' classical strategy recorded from a kinematic game
(smooth, as in a played game; ``steering="random"`` draws bang-bang angles, for which MuJoCo's
solver works about 2.5 times harder and the fixed per-step costs weigh less).
Gymnasium and PettingZoo are optional: without them their figures are left out with a note.
"""
from __future__ import annotations

import math
import time

import numpy as np

FAR_START = (40.0, 40.0, 0.0)     # 56.6 m away: no capture within 300 periods (closing speed <= 1.5 m/s)
TIME_LIMIT = 1e9                  # s: no truncation while timing


STEERINGS = ("classical", "random")


def _actions(steps: int, game_config, steering: str = "classical", seed: int = 0) -> np.ndarray:
    """(steps, 2) open-loop steering [pursuer, evader] within the limits: "classical" replays both
    robots' classical strategy of a kinematic game from FAR_START (smooth, as a played game),
    "random" draws each period's angles uniformly (bang-bang: MuJoCo's solver works harder)."""
    limits = np.asarray(game_config.steer_limits)
    if steering == "random":
        return np.random.default_rng(seed).uniform(-1.0, 1.0, (steps, 2)) * limits
    from ...control.policies import ClassicalPolicy
    from ...core.config import EVADER, PURSUER
    from ...core.game import BatchedGame
    game = BatchedGame(game_config, 1, "kinematic")
    observation = game.reset(np.array([FAR_START]), max_plays=steps, pursuer_starts=np.array([game_config.pursuer_start]))
    pursuer, evader = ClassicalPolicy(PURSUER, game_config), ClassicalPolicy(EVADER, game_config)
    out = np.empty((steps, 2))
    for k in range(steps):
        out[k] = pursuer(observation)[0], evader(observation)[0]
        observation = game.step(out[k, :1], out[k, 1:]).observation
    return out


def _median(values) -> float:
    return float(np.median(np.asarray(values, dtype=float)))


class _Timed:
    """One workload: `prepare()` (untimed) then `run()` (timed), `periods` control periods per run."""

    def __init__(self, name: str, prepare, run, periods: int):
        self.name, self.prepare, self.run, self.periods = name, prepare, run, periods
        self.seconds: list[float] = []

    def measure(self) -> None:
        self.prepare()
        start = time.perf_counter()
        self.run()
        self.seconds.append(time.perf_counter() - start)


def _mode_workloads(mode: str, physics, steps: int, steering_kind: str, notes: list[str]) -> tuple[list[_Timed], list, dict]:
    import mujoco

    from ...control.policies import ClassicalPolicy
    from ...core.config import EVADER
    from ...envs.chase import load as load_chase

    options = dict(evader_start=FAR_START, time_limit=TIME_LIMIT, physics=physics)
    closers = []
    env = load_chase(mode=mode, **options)
    closers.append(env.close)
    game_config = env.task.game_config
    steering = _actions(steps, game_config, steering_kind)
    dm_actions = [[np.array([p]), np.array([e])] for p, e in steering]
    workloads, info = [], {}

    def dm_run(environment, actions):
        step = environment.step
        for action in actions:
            step(action)

    workloads.append(_Timed("env", env.reset, lambda: dm_run(env, dm_actions), steps))

    if mode == "physics":
        model = env.physics.model.ptr
        raw = mujoco.MjData(model)
        env.reset()
        simulator = env.task.game.simulator
        substeps = simulator.substeps
        info.update(substeps=substeps, timestep=float(model.opt.timestep))
        ctrl = simulator.servo_targets(steering, np.array(env.physics.data.ctrl))
        held = simulator.physics.steer_rate_limit is None         # one servo target per period
        if not held:
            notes.append("physics.steer_rate_limit is set: the limit writes ctrl before each substep")

        def raw_prepare():
            env.reset()
            mujoco.mj_copyData(raw, model, env.physics.data.ptr)

        def raw_run():
            target = raw.ctrl
            for k in range(steps):
                if held:
                    target[:] = ctrl[k, 0]
                    mujoco.mj_step(model, raw, substeps)
                else:
                    for j in range(substeps):
                        target[:] = ctrl[k, j]
                        mujoco.mj_step(model, raw)

        workloads.append(_Timed("limit", raw_prepare, raw_run, steps))

    # Gymnasium: the learner steers the pursuer, the classical evader is the opponent
    try:
        import gymnasium

        import pe_mujoco.gym  # noqa: F401  (registers the ids)
    except ImportError:
        notes.append("gymnasium is not installed: no Gymnasium figures")
    else:
        gym_env = gymnasium.make("pe_mujoco/PursuerChase-v0", mode=mode, **options)
        closers.append(gym_env.close)
        own = [np.array([p]) for p in steering[:, 0]]
        twin = load_chase(mode=mode, **options)
        closers.append(twin.close)
        opponent = ClassicalPolicy(EVADER, game_config)

        def gym_run():
            step = gym_env.step
            for action in own:
                step(action)

        def baseline_run():
            step, game = twin.step, twin.task.game
            for action in own:
                other = np.asarray(opponent(game.observation()), dtype=np.float64).reshape(1)
                step([action, other])

        workloads.append(_Timed("gym", lambda: gym_env.reset(seed=0), gym_run, steps))
        workloads.append(_Timed("gym_baseline", twin.reset, baseline_run, steps))

    try:
        import pettingzoo  # noqa: F401

        from ... import pettingzoo as chase_pettingzoo
    except ImportError:
        notes.append("pettingzoo is not installed: no PettingZoo figures")
    else:
        parallel = chase_pettingzoo.parallel_env(mode=mode, **options)
        closers.append(parallel.close)
        parallel_actions = [{chase_pettingzoo.PURSUER_NAME: p, chase_pettingzoo.EVADER_NAME: e} for p, e in dm_actions]

        def parallel_run():
            step = parallel.step
            for action in parallel_actions:
                step(action)

        aec = chase_pettingzoo.env(mode=mode, **options)
        closers.append(aec.close)
        aec_actions = [a for pair in dm_actions for a in pair]

        def aec_run():
            step = aec.step
            for action in aec_actions:
                step(action)

        workloads.append(_Timed("pettingzoo_parallel", lambda: parallel.reset(seed=0), parallel_run, steps))
        workloads.append(_Timed("pettingzoo_aec", lambda: aec.reset(seed=0), aec_run, steps))
    return workloads, closers, info


def _mode_rates(mode: str, physics, rounds: int, steps: int, steering: str, notes: list[str]) -> dict:
    workloads, closers, info = _mode_workloads(mode, physics, steps, steering, notes)
    try:
        for workload in workloads:           # warm-up: numba kernels, first-step checks of the wrappers
            workload.prepare()
            workload.run()
        for r in range(rounds):
            shift = r % len(workloads)
            for workload in workloads[shift:] + workloads[:shift]:
                workload.measure()
    finally:
        for close in closers:
            close()
    by_name = {w.name: w for w in workloads}
    rates: dict = dict(info)
    for name, workload in by_name.items():
        rates[f"{name}_steps_per_s"] = _median([workload.periods / s for s in workload.seconds])
        rates[f"{name}_us_per_step"] = _median([1e6 * s / workload.periods for s in workload.seconds])

    def ratio(a: str, b: str) -> float:
        return _median([x / y for x, y in zip(by_name[a].seconds, by_name[b].seconds)])

    if "limit" in by_name:
        rates["env_vs_limit"] = ratio("limit", "env")            # rate / limit rate = limit time / env time
    if "gym" in by_name:
        rates["gym_overhead"] = ratio("gym", "gym_baseline") - 1.0
    if "pettingzoo_parallel" in by_name:
        rates["pettingzoo_parallel_overhead"] = ratio("pettingzoo_parallel", "env") - 1.0
        rates["pettingzoo_aec_overhead"] = ratio("pettingzoo_aec", "env") - 1.0
    return rates


def env_rates(physics=None, rounds: int = 5, steps: int = 300, modes=("kinematic", "physics"),
              steering: str = "classical") -> dict:
    """Steps per second of the single environments and their ratios (see the module's docstring):
    ``{mode: {"env_steps_per_s", "env_us_per_step", ["limit_steps_per_s", "env_vs_limit", "substeps", "timestep"],
    "gym_overhead", "pettingzoo_parallel_overhead", "pettingzoo_aec_overhead", ...}, "notes": [...]}``.
    `physics`: the PhysicsConfig (or dict of its fields) of the physics-mode scene; `steering`: the
    open-loop actions every workload takes, "classical" (a played game's) or "random"."""
    if not isinstance(rounds, int) or rounds < 1 or not isinstance(steps, int) or steps < 1:
        raise ValueError(f"rounds and steps must be integers >= 1, got {rounds!r}, {steps!r}")
    if steering not in STEERINGS:
        raise ValueError(f"steering must be one of {list(STEERINGS)}, got {steering!r}")
    notes: list[str] = []
    result: dict = {"rounds": rounds, "steps": steps, "steering": steering}
    for mode in modes:
        result[mode] = _mode_rates(mode, physics, rounds, steps, steering, notes)
    result["notes"] = sorted(set(notes))
    return result


def format_env_rates(result: dict) -> str:
    """The figures of :func:`env_rates` as a few lines of text."""
    lines = []
    for mode in ("kinematic", "physics"):
        rates = result.get(mode)
        if not rates:
            continue
        line = f"{mode:9s} dm env {rates['env_steps_per_s']:8.0f} steps/s ({rates['env_us_per_step']:.0f} us/step)"
        if "env_vs_limit" in rates:
            line += (f", {rates['env_vs_limit']:.0%} of the single-world limit "
                     f"({rates['limit_steps_per_s']:.0f} periods/s of {rates['substeps']} bare mj_step)")
        lines.append(line)
        overheads = [(label, rates.get(key)) for label, key in (("gym", "gym_overhead"),
                                                                ("pettingzoo parallel", "pettingzoo_parallel_overhead"),
                                                                ("pettingzoo AEC", "pettingzoo_aec_overhead"))]
        shown = [f"{label} {value:+.0%}" for label, value in overheads if value is not None and math.isfinite(value)]
        if shown:
            lines.append(f"{'':9s} adapter overhead on top of the dm env: " + ", ".join(shown))
    lines.extend(f"note: {note}" for note in result.get("notes", []))
    return "\n".join(lines)


if __name__ == "__main__":      # python -m pe_mujoco.study.bench.envs
    print(format_env_rates(env_rates()))
