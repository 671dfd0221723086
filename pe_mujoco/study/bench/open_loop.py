"""Open-loop references for the closed-loop physics benches: the servo targets a closed loop applied,
recorded in an untimed pass, then replayed by ``mujoco.batch`` alone, with no game and no controller.

A closed loop and a replay of its own controls ask MuJoCo for the same work (the same worlds, the same
steering changes every period), so the share of the replay's rate that the closed loop reaches is what
the game, the controllers and the environment cost on top of MuJoCo. An open loop of constant controls
is faster than either: steady circles settle MuJoCo's solver sooner than steering that changes.
"""
from __future__ import annotations

import time

import numpy as np


class ControlRecorder:
    """A stand-in for a simulator's ``mujoco.batch.Batch`` that copies every world's ``ctrl`` as a rollout
    starts (the servo targets of that period), and the worlds' state as the first one starts, and passes
    everything else through to the Batch."""

    def __init__(self, worlds):
        self.worlds, self.controls, self.first = worlds, [], None

    def rollout(self, *args, **kwargs):
        if self.first is None:
            self.first = np.array(self.worlds.state)
        self.controls.append(np.array(self.worlds.bind("ctrl")))
        return self.worlds.rollout(*args, **kwargs)

    def __getattr__(self, name):
        return getattr(self.worlds, name)


def record_controls(simulator, run) -> tuple[np.ndarray, np.ndarray]:
    """Run `run()` (closed-loop periods of `simulator`, a PhysicsSimulator, on every world) untimed: the worlds'
    state as its first period starts (B, nstate) and the servo targets of every period (periods, B, nu). A
    game restarted in place during the run is not restarted in the replay, which goes on driving that world."""
    simulator.worlds = recorder = ControlRecorder(simulator.worlds)
    try:
        run()
    finally:
        simulator.worlds = recorder.worlds
    return recorder.first, np.stack(recorder.controls)


def replay_timer(simulator, recorded: tuple[np.ndarray, np.ndarray]):
    """A timer (seconds) of `recorded`'s periods replayed open-loop on a Batch of the simulator's model and
    thread count: from the recorded first state, each period's servo targets, ``step(nstep=substeps)``."""
    from mujoco import batch as mujoco_batch
    first, controls = recorded
    worlds = mujoco_batch.Batch(simulator.model, nsim=first.shape[0], nthread=simulator.threads)
    ctrl, substeps = worlds.bind("ctrl"), simulator.substeps

    def run() -> float:
        worlds.state[:] = first
        worlds.forward()
        start = time.perf_counter()
        for period in controls:
            ctrl[:] = period
            worlds.step(nstep=substeps)
        return time.perf_counter() - start
    return run
