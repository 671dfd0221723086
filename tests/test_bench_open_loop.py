"""The open-loop reference of the physics benches (pe_mujoco.study.bench.open_loop): the closed loop's own
servo targets, replayed by mujoco.batch alone, are the same MuJoCo work."""
import numpy as np
from mujoco import batch as mujoco_batch

from pe_mujoco.control.policies import random_fuzzy_players
from pe_mujoco.control.rollout import play_games
from pe_mujoco.core.config import GameConfig
from pe_mujoco.core.game import BatchedGame
from pe_mujoco.study.bench.open_loop import record_controls, replay_timer


def test_replaying_the_recorded_servo_targets_retraces_the_closed_loop_and_times_it():
    game_config = GameConfig()
    game = BatchedGame(game_config, 3, "physics")
    pursuer, evader = random_fuzzy_players(game_config, 3)
    far = np.tile([1000.0, 0.0], (3, 1))                         # no capture: every world plays every period
    play_games(game, pursuer, evader, far, 2)
    simulator = game.simulator
    first, controls = record_controls(simulator, lambda: play_games(game, pursuer, evader, far, 6))
    assert controls.shape == (6, 3, simulator.model.nu)
    assert np.abs(np.diff(controls, axis=0)).max() > 0           # the fuzzy steering changes the targets
    assert type(simulator.worlds) is mujoco_batch.Batch          # the recorder is gone again
    worlds = mujoco_batch.Batch(simulator.model, nsim=3, nthread=1)
    worlds.state[:] = first
    worlds.forward()
    for period in controls:                                      # the replay, written out by hand
        worlds.bind("ctrl")[:] = period
        worlds.step(nstep=simulator.substeps)
    np.testing.assert_allclose(worlds.state, simulator.worlds.state, rtol=0, atol=1e-9)
    seconds = replay_timer(simulator, (first, controls))
    assert seconds() > 0 and seconds() > 0                       # it can be timed again and again
    game.close()
