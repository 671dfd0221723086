"""The single environments' lean step (issue 14): what a user can rely on after a step, the
trajectory bit for bit the batched simulator's, edits to env.physics acting on the very next
step, and the adapters giving exactly what the dm_control observations give."""
import copy
import math
import sys

import mujoco
import numpy as np
import pytest

from pe_mujoco import suite
from pe_mujoco.core.config import ConfigError, GameConfig
from pe_mujoco.core.game import BatchedGame
from pe_mujoco.core.physics import PhysicsSimulator

INTEGRATION = mujoco.mjtState.mjSTATE_INTEGRATION


def steering_sequence(steps, seed=0):
    return np.random.default_rng(seed).uniform(-1.0, 1.0, (steps, 2)) * [0.5, 1.0]


def integration_state(model, data):
    state = np.empty(mujoco.mj_stateSize(model, INTEGRATION))
    mujoco.mj_getState(model, data, state, INTEGRATION)
    return state


def data_copy(model, data):
    """A new MjData of `model` holding a copy of `data` (what the env left after its step)."""
    copied = mujoco.MjData(model)
    mujoco.mj_copyData(copied, model, data)
    return copied


def batched_twin(env, physics=None, model=None):
    """A one-game batch (mujoco.batch) from the env's start, on the env's model or `model`."""
    config = env.task.game_config
    simulator = PhysicsSimulator(config, 1, physics, model=model)
    game = BatchedGame(config, 1, "physics", simulator=simulator)
    game.reset(env.task.evader_start[None], max_plays=10 ** 6, pursuer_starts=env.task.pursuer_start[None])
    return game


@pytest.mark.parametrize("physics", [None, {"steer_rate_limit": 2.0}, {"collide_cars": True}])
def test_the_env_steps_bit_for_bit_as_the_batched_simulator(physics):
    env = suite.load(mode="physics", evader_start=(3.0, 2.0, 0.5), physics=physics, time_limit=1e9)
    env.reset()
    game = batched_twin(env, physics)
    model, data = env.physics.model.ptr, env.physics.data.ptr
    for u_p, u_e in steering_sequence(40):
        step = env.step([np.array([u_p]), np.array([u_e])])
        result = game.step([u_p], [u_e])
        batch = game.simulator.worlds.state[0]
        np.testing.assert_array_equal(integration_state(model, data)[1:], batch[1:])    # all but the clock
        np.testing.assert_array_equal(step.observation[0]["pose"], result.observation.poses[0, 0])
        np.testing.assert_array_equal(step.observation[1]["pose"], result.observation.poses[0, 1])
        assert step.reward == result.reward[0].tolist()
        if step.last():
            assert step.discount == 0.0 and result.captured[0]
            break
    env.close()
    game.close()


def test_dm_controls_own_physics_step_after_ours_is_a_whole_mj_step():
    """dm_control's Physics.step (mj_step2 first, then mj_step1) assumes the data was left
    position-consistent: after env.step it must equal a whole mj_step of the same state."""
    env = suite.load(mode="physics", evader_start=(6.0, 7.0, 0.0))
    env.reset()
    model = env.physics.model.ptr
    for _ in range(3):
        env.step([np.array([0.4]), np.array([-0.3])])
        whole = data_copy(model, env.physics.data.ptr)
        mujoco.mj_step(model, whole)
        env.physics.step()                               # dm_control's split step on the env's own data
        np.testing.assert_array_equal(integration_state(model, env.physics.data.ptr)[1:],
                                      integration_state(model, whole)[1:])   # all but the clock
    env.close()


def test_after_a_step_positions_contacts_and_sites_follow_qpos():
    env = suite.load(mode="physics", evader_start=(6.0, 7.0, 0.0))
    env.reset()
    model, data = env.physics.model.ptr, env.physics.data.ptr
    for _ in range(4):
        step = env.step([np.array([0.5]), np.array([-0.2])])
        fresh = data_copy(model, data)
        mujoco.mj_forward(model, fresh)                 # what the state now gives
        for name in ("xpos", "xquat", "geom_xpos", "site_xpos", "site_xmat", "cam_xpos", "qvel"):
            np.testing.assert_array_equal(getattr(data, name), getattr(fresh, name), err_msg=name)
        assert data.ncon == fresh.ncon == 8
        np.testing.assert_array_equal(data.contact.pos[:data.ncon], fresh.contact.pos[:fresh.ncon])
        positions = [model.sensor_adr[model.sensor(f"{role}/reference_pos").id] for role in ("pursuer", "evader")]
        for adr in positions:
            np.testing.assert_array_equal(data.sensordata[adr: adr + 3], fresh.sensordata[adr: adr + 3])
        for r, role in enumerate(("pursuer", "evader")):
            np.testing.assert_allclose(env.physics.car_pose(role), step.observation[r]["pose"], atol=1e-12)
    assert env.physics.data.time == pytest.approx(0.4, abs=1e-12)
    env.close()


def test_a_model_edit_acts_from_the_first_substep_of_the_next_step():
    """Heavier chassis and weaker drive in env.physics.model: the next steps are those of a batch on
    a model edited the same way from the start of that step."""
    env = suite.load(mode="physics", evader_start=(6.0, 7.0, 0.0), time_limit=1e9)
    env.reset()
    actions = steering_sequence(12, seed=3)
    for u_p, u_e in actions[:4]:
        env.step([np.array([u_p]), np.array([u_e])])
    model, data = env.physics.model.ptr, env.physics.data.ptr
    chassis = model.body("pursuer/chassis").id
    drive = model.actuator("evader/drive").id
    model.body_mass[chassis] *= 3.0
    model.actuator_gainprm[drive, 0] *= 0.5
    model.actuator_biasprm[drive, 2] *= 0.5
    edited = copy.deepcopy(model)
    twin = mujoco.MjData(edited)
    mujoco.mj_copyData(twin, edited, data)
    substeps = env.task.game.simulator.substeps
    for u_p, u_e in actions[4:]:
        env.step([np.array([u_p]), np.array([u_e])])
        twin.ctrl[:] = data.ctrl                         # the period's servo targets
        mujoco.mj_step(edited, twin, substeps)
        np.testing.assert_array_equal(data.qpos, twin.qpos)
        np.testing.assert_array_equal(data.qvel, twin.qvel)
    env.close()


def test_a_qpos_edit_between_steps_is_where_the_next_step_starts():
    env = suite.load(mode="physics", evader_start=(6.0, 7.0, 0.0), time_limit=1e9)
    env.reset()
    env.step([np.zeros(1), np.zeros(1)])
    root = env.task.game.simulator.cars[1].qpos_root
    env.physics.data.qpos[root: root + 2] += [-5.0, -6.0]          # the evader jumps next to the pursuer's path
    step = env.step([np.zeros(1), np.zeros(1)])
    evader = step.observation[1]["pose"]
    assert evader[0] == pytest.approx(6.0 + 0.1 - 5.0, abs=0.01) and evader[1] == pytest.approx(1.0, abs=0.01)
    env.close()


def test_xfrc_applied_acts_on_the_next_step_exactly_as_on_bare_mujoco():
    env = suite.load(mode="physics", evader_start=(6.0, 7.0, 0.0), time_limit=1e9)
    env.reset()
    env.step([np.array([0.3]), np.zeros(1)])
    model, data = env.physics.model.ptr, env.physics.data.ptr
    data.xfrc_applied[model.body("evader/chassis").id, :3] = [40.0, -30.0, 100.0]
    twin = data_copy(model, data)
    env.step([np.array([0.3]), np.zeros(1)])
    twin.ctrl[:] = data.ctrl                                           # the same servo targets
    mujoco.mj_step(model, twin, env.task.game.simulator.substeps)
    np.testing.assert_array_equal(data.qpos, twin.qpos)
    env.close()


def test_the_kinematic_scene_follows_the_game_after_each_step():
    env = suite.load(mode="kinematic", evader_start=(6.0, 7.0, 0.3))
    env.reset()
    model, data = env.physics.model.ptr, env.physics.data.ptr
    for _ in range(5):
        step = env.step([np.array([0.4]), np.array([-0.9])])
        for r, role in enumerate(("pursuer", "evader")):
            np.testing.assert_allclose(env.physics.car_pose(role), step.observation[r]["pose"], atol=1e-9)
            adr = model.sensor_adr[model.sensor(f"{role}/reference_pos").id]
            np.testing.assert_allclose(data.sensordata[adr: adr + 2], step.observation[r]["pose"][:2], atol=1e-9)
        fresh = data_copy(model, data)
        mujoco.mj_forward(model, fresh)
        for name in ("xpos", "xmat", "geom_xpos", "site_xpos", "cam_xpos", "cam_xmat", "light_xpos", "subtree_com"):
            np.testing.assert_allclose(getattr(data, name), getattr(fresh, name), atol=1e-12, err_msg=name)
    left, right = env.physics.steering_angles("pursuer")
    assert left > right > 0.3
    assert data.time == pytest.approx(0.5)
    env.close()


def test_the_control_period_need_not_be_a_multiple_of_the_scenes_timestep_in_kinematic_mode():
    env = suite.load(mode="kinematic", control_timestep=0.05, time_limit=1.0, evader_start=(6.0, 7.0, 0.0))
    assert env.control_timestep() == 0.05
    step, steps = env.reset(), 0
    while not step.last():
        step = env.step([np.zeros(1), np.zeros(1)])
        steps += 1
    assert steps == 20 and env.physics.data.time == pytest.approx(1.0)
    with pytest.raises(ConfigError, match="physics.timestep"):
        suite.load(mode="physics", control_timestep=0.05)          # 20 ms steps cannot make 50 ms


def test_advance_is_step_without_the_observation():
    a = suite.load(mode="physics", evader_start=(6.0, 7.0, 0.0), time_limit=0.5)
    b = suite.load(mode="physics", evader_start=(6.0, 7.0, 0.0), time_limit=0.5)
    a.reset(), b.reset()
    for _ in range(5):
        action = [np.array([0.5]), np.array([-1.0])]
        step = a.step(action)
        reward, discount = b.advance(action)
        assert reward == step.reward and discount == (None if step.mid() else step.discount)
    with pytest.raises(RuntimeError, match="reset"):
        b.advance([np.zeros(1), np.zeros(1)])
    assert b.reset().first()
    a.close(), b.close()


def test_observation_arrays_are_fresh_and_independent():
    env = suite.load(evader_start=(6.0, 7.0, 0.0))
    env.reset()
    pursuer, evader = env.step([np.zeros(1), np.zeros(1)]).observation
    arrays = list(pursuer.values()) + list(evader.values())
    for i, a in enumerate(arrays):
        for b in arrays[i + 1:]:
            assert not np.shares_memory(a, b)
    evader_position = evader["pose"][:2].copy()
    pursuer["opponent_position"][:] = 0.0                    # one agent's array is its own
    np.testing.assert_array_equal(evader["pose"][:2], evader_position)
    env.close()


# -- the adapters: exactly the dm_control observations, flattened --------------------------------------
gymnasium = pytest.importorskip("gymnasium")
pettingzoo = pytest.importorskip("pettingzoo")


@pytest.mark.parametrize("mode", ["kinematic", "physics"])
@pytest.mark.parametrize("options", [{}, {"observation": "relative", "dtype": np.float32, "normalize_actions": True}])
def test_pettingzoo_observations_rewards_and_infos_are_the_dm_envs(mode, options):
    from pe_mujoco.envs.adapters import flatten, relative
    from pe_mujoco.pettingzoo import parallel_env
    env = parallel_env(mode=mode, evader_start=(3.0, 2.0, 0.0), time_limit=2.0, **options)
    reference = suite.load(mode=mode, evader_start=(3.0, 2.0, 0.0), time_limit=2.0)
    observations, _ = env.reset(seed=0)
    dm = reference.reset()
    scale = np.array([0.5, 1.0]) if options.get("normalize_actions") else np.ones(2)
    dtype = options.get("dtype", np.float64)

    def expected(dm_observation, r):
        if options.get("observation") == "relative":
            return relative(dm_observation[r], dm_observation[1 - r], dtype)
        return flatten(dm_observation[r], dtype)

    for actions in steering_sequence(25, seed=4):
        for r, agent in enumerate(("pursuer_0", "evader_0")):
            np.testing.assert_array_equal(observations[agent], expected(dm.observation, r))
            assert observations[agent].dtype == dtype
        if not env.agents:
            break
        given = actions / [0.5, 1.0] if options.get("normalize_actions") else actions
        observations, rewards, terminations, truncations, infos = env.step(
            {"pursuer_0": given[:1].astype(dtype), "evader_0": given[1:].astype(dtype)})
        dm = reference.step([np.asarray(given[:1].astype(dtype), dtype=np.float64) * scale[0],
                             np.asarray(given[1:].astype(dtype), dtype=np.float64) * scale[1]])
        assert [rewards["pursuer_0"], rewards["evader_0"]] == dm.reward
        assert infos["pursuer_0"] == infos["evader_0"] and infos["pursuer_0"] is not infos["evader_0"]
        assert infos["pursuer_0"]["time"] == reference.physics.data.time
        assert truncations["pursuer_0"] == (dm.last() and dm.discount == 1.0)
    assert not env.agents                                     # 2 s: the time limit ended it
    env.close(), reference.close()


def test_gymnasium_step_is_the_dm_env_and_the_opponents_step():
    import pe_mujoco.gym  # noqa: F401
    from pe_mujoco.control.policies import ClassicalPolicy
    from pe_mujoco.envs.adapters import flatten
    env = gymnasium.make("pe_mujoco/EvaderChase-v0", mode="physics", evader_start=(3.0, 2.0, 0.0), time_limit=1.0)
    reference = suite.load(mode="physics", evader_start=(3.0, 2.0, 0.0), time_limit=1.0)
    opponent = ClassicalPolicy(0, GameConfig())
    observation, _ = env.reset(seed=0)
    reference.reset()
    done = False
    for (u_e,) in steering_sequence(12, seed=5)[:, 1:]:
        other = opponent(reference.task.game.observation())
        observation, reward, terminated, truncated, info = env.step(np.array([u_e]))
        step = reference.step([other, np.array([u_e])])
        np.testing.assert_array_equal(observation, flatten(step.observation[1]))
        assert reward == step.reward[1] and truncated == step.last() and not terminated
        assert info == {"captured": False, "time": reference.physics.data.time, "failed": False, "failure_reason": ""}
        done = terminated or truncated
        if done:
            break
    assert done
    env.close(), reference.close()


def _aec_record(env, actions):
    """Everything an AEC user sees, agent step by agent step, until every agent is done."""
    env.reset(seed=0)
    seen, k = [], 0
    for agent in env.agent_iter(max_iter=200):
        observation, reward, termination, truncation, info = env.last()
        seen.append((agent, observation.tolist(), reward, termination, truncation, dict(info), list(env.agents),
                     dict(env.rewards), dict(env._cumulative_rewards)))
        if termination or truncation:
            env.step(None)
        else:
            env.step(actions[k // 2, 0 if agent == "pursuer_0" else 1:][:1])
            k += 1
    seen.append(("end", env.agents, getattr(env, "agent_selection", None)))
    return seen


@pytest.mark.parametrize("ending", [{"time_limit": 0.8}, {"evader_start": (0.6, 0.0, 0.0), "time_limit": 5.0}])
def test_the_aec_env_is_pettingzoos_generic_wrapper_step_for_step(ending):
    from pettingzoo.utils import conversions

    from pe_mujoco import pettingzoo as chase
    actions = np.zeros((200, 2))
    ours = _aec_record(chase.raw_env(mode="kinematic", **ending), actions)
    generic = _aec_record(conversions.parallel_to_aec_wrapper(chase.parallel_env(mode="kinematic", **ending)), actions)
    assert ours == generic


# -- the bench figures --------------------------------------------------------------------------------
def test_env_rates_reports_every_figure_and_runs_without_gymnasium(monkeypatch):
    from pe_mujoco.study.bench.envs import env_rates, format_env_rates
    result = env_rates(rounds=1, steps=5)
    for mode in ("kinematic", "physics"):
        rates = result[mode]
        for key in ("env_steps_per_s", "gym_overhead", "pettingzoo_parallel_overhead", "pettingzoo_aec_overhead"):
            assert math.isfinite(rates[key]), key
    assert 0 < result["physics"]["env_vs_limit"] and "limit_steps_per_s" in result["physics"]
    assert "single-world limit" in format_env_rates(result)
    monkeypatch.setitem(sys.modules, "gymnasium", None)
    monkeypatch.setitem(sys.modules, "pettingzoo", None)
    bare = env_rates(rounds=1, steps=3, modes=("kinematic",))
    assert "gym_overhead" not in bare["kinematic"] and len(bare["notes"]) == 2
