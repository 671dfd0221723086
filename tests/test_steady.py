"""Steady states where tyres slide (pe_mujoco.core.steady): the converged preset is the reference, the
default as a run steps it (physics.sliding) gives its answer, and every answer keeps Coulomb's bound.

The expected values are computed here by the converged preset (0.125 ms steps: `pe-mujoco models --part
steady --check` measures it against half that step and ten times its impratio on the whole grid), never
copied from a run; each is checked against Coulomb's bound at the centre of mass: a car that turns on a
circle of radius R at speed v needs v^2 / R of lateral acceleration, and tyres give at most mu g."""
import dataclasses
import math
import warnings

import pytest

from pe_mujoco.core import steady
from pe_mujoco.core.config import SLIDING_STEPS, ConfigError, G, GameConfig, PhysicsConfig
from pe_mujoco.core.physics import SingleWorldSimulator
from pe_mujoco.core.scene import SlidingNotice, compile_model, physics_as_run

D = steady.Drive
# four worlds, both cars in each: the sliding points, in each level of the sliding rule that refines
#   world 0 (mu 0.1, 5.0 mu g): the pursuer at 3 m/s and u = 0.3, the evader at 1 m/s and full lock
#   world 1 (mu 0.4, 2.2 mu g): the pursuer at 4 m/s and u = 0.5 (a drift), the evader at 2 m/s and full lock
#   world 2 (mu 0.1, 8.9 mu g): the pursuer at 4 m/s and u = 0.3 (power oversteer), the evader at 2 m/s, u = 0.3
#   world 3 (mu 0.4, 1.25 mu g): the pursuer at 3 m/s and u = 0.5, the evader at 1.5 m/s and full lock
SLIDING = [(D("pursuer", 0.1, 3.0, 0.3), D("evader", 0.1, 1.0, 1.0)),
           (D("pursuer", 0.4, 4.0, 0.5), D("evader", 0.4, 2.0, 1.0)),
           (D("pursuer", 0.1, 4.0, 0.3), D("evader", 0.1, 2.0, 0.3)),
           (D("pursuer", 0.4, 3.0, 0.5), D("evader", 0.4, 1.5, 1.0))]
ICE_SMALL_STEER, ICE_FULL_LOCK, DRIFT, SPIN_OUT = 0, 1, 2, 4      # indices into the flat list of steady states
POINTS = range(2 * len(SLIDING))
AT_REFERENCE_STEP = (0, 2)             # the worlds whose demand (5.0 and 8.9 mu g) the rule steps at the reference's step
DRIVEN = [i for i in POINTS if i // 2 not in AT_REFERENCE_STEP]


@pytest.fixture(scope="module")
def converged():
    return steady.steady_states(PhysicsConfig.preset("converged"), SLIDING)


REFERENCE_OPTIONS = steady.world_options(PhysicsConfig.preset("converged"), SLIDING)     # each world's, as run


def as_reference(options: PhysicsConfig, world: int) -> bool:
    """Whether a world's options, as a run steps them, are those the converged preset steps it at (so its
    answer is the reference's)."""
    reference = REFERENCE_OPTIONS[world]
    return (math.isclose(options.timestep, reference.timestep, rel_tol=1e-9)
            and dataclasses.replace(options, timestep=reference.timestep) == reference)


@pytest.fixture(scope="module")
def default_as_run():
    """({flat index: steady state} of the default as a run steps each world, the worlds' options). Only the
    worlds not stepped at the reference's own options are driven (the others' answer is the reference's:
    as_reference)."""
    options = steady.world_options(PhysicsConfig(), SLIDING)
    own = [w for w, o in enumerate(options) if not as_reference(o, w)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SlidingNotice)
        driven = steady.steady_states(PhysicsConfig(), [SLIDING[w] for w in own])
    indices = [2 * w + r for w in own for r in range(2)]          # steady_states' flat order, pursuer first
    return dict(zip(indices, driven)), options


def coulomb_holds(point: dict) -> bool:
    """The centre of mass's lateral acceleration v^2 / R within mu g (1% for the fit)."""
    return point["com_speed_m_s"] ** 2 / point["com_radius_m"] <= 1.01 * point["friction"] * G


@pytest.mark.parametrize("index", POINTS)
def test_every_converged_steady_state_keeps_coulombs_bound_at_the_centre_of_mass(converged, index):
    assert converged[index]["class"] in steady.STEADY_CLASSES
    assert coulomb_holds(converged[index])


def test_the_ideal_circle_needs_more_than_friction_gives_at_the_sliding_points(converged):
    for index in (ICE_SMALL_STEER, ICE_FULL_LOCK, DRIFT, SPIN_OUT):
        point = converged[index]
        ideal = point["speed_command"] ** 2 / point["radius_ideal_m"]
        assert ideal > point["friction"] * G          # so eq. (1) cannot be the reference here


def test_on_ice_at_3_m_s_and_u_0_3_the_pursuer_drifts_on_the_friction_circle(converged):
    # the "spin-out": at 1 ms it is one, at the converged step the car keeps its speed and drifts
    # wide, its centre of mass at the friction limit (v^2 / R within 10% of mu g)
    point = converged[ICE_SMALL_STEER]
    assert point["class"] == "drift"
    assert point["slip_deg"] < 5.0
    assert point["speed_m_s"] == pytest.approx(3.0, rel=0.02)
    assert point["radius_m"] > 2.5 * point["radius_ideal_m"]                  # the ideal 3.2 m needs 2.8 mu g
    assert point["com_speed_m_s"] ** 2 / point["com_radius_m"] > 0.9 * point["friction"] * G


def test_a_coarser_step_than_the_rule_takes_spins_that_pursuer_out(converged):
    # why the sliding rule's top level is the reference's own step: at 0.25 ms the same car spins out
    step = 2 * PhysicsConfig.preset("converged").timestep                  # 0.25 ms
    assert step < SLIDING_STEPS[-2][1]                                      # finer than the level below the top
    coarse = steady.steady_states(PhysicsConfig.preset("converged", timestep=step, sliding="allow"), SLIDING[:1])
    assert coarse[ICE_SMALL_STEER]["class"] == "spin-out"
    assert coarse[ICE_SMALL_STEER]["radius_m"] < 0.5 * converged[ICE_SMALL_STEER]["radius_m"]


def test_on_ice_at_4_m_s_the_unlimited_drive_spins_the_pursuer_out(converged):
    # the velocity servo holds the rear wheels at 4 m/s whatever the grip: the rear axle breaks away
    point = converged[SPIN_OUT]
    assert point["class"] == "spin-out"
    assert point["slip_deg"] > steady.SPIN_SLIP_DEG
    assert point["wheel_speed_m_s"] == pytest.approx(4.0, rel=0.02)
    assert point["speed_m_s"] < point["wheel_speed_m_s"] / steady.SPIN_WHEEL_RATIO
    assert point["radius_m"] < point["radius_ideal_m"]          # a doughnut, tighter than the ideal 3.2 m


def test_at_mu_0_4_and_4_m_s_the_pursuer_drifts_on_a_wider_circle(converged):
    point = converged[DRIFT]
    assert point["class"] == "drift"
    assert point["slip_deg"] < steady.SPIN_SLIP_DEG
    assert point["radius_m"] > 1.05 * point["radius_ideal_m"]
    assert point["com_radius_m"] >= point["com_speed_m_s"] ** 2 / (1.01 * point["friction"] * G)


def test_the_evader_at_full_lock_on_ice_turns_wider_than_eq_1_at_a_speed_friction_allows(converged):
    point = converged[ICE_FULL_LOCK]
    assert point["class"] == "drift"
    assert point["radius_m"] > 1.05 * point["radius_ideal_m"]      # the ideal 0.64 m needs 1.6 mu g
    assert point["speed_m_s"] <= point["speed_command"]


def test_every_refining_level_of_the_sliding_rule_is_tested_here(default_as_run):
    _, options = default_as_run
    steps = sorted({options[w].timestep for w in range(len(SLIDING))})
    refining = sorted(step for _, step, _ in SLIDING_STEPS if math.isfinite(step))       # 0.125, 0.5 and 2 ms
    assert steps == pytest.approx(refining, rel=1e-9)
    # at the top level a run steps at the reference's own options, so its answer is the reference's
    assert [w for w, o in enumerate(options) if as_reference(o, w)] == list(AT_REFERENCE_STEP)


@pytest.mark.parametrize("index", DRIVEN)
def test_the_default_as_a_run_steps_it_gives_the_converged_steady_state(converged, default_as_run, index):
    points, options = default_as_run
    here, reference = points[index], converged[index]
    assert options[index // 2].timestep < PhysicsConfig().timestep         # physics.sliding = refine stepped finer
    assert here["timestep"] == pytest.approx(options[index // 2].timestep)  # and the world ran at that step
    assert here["class"] == reference["class"]
    assert here["radius_m"] == pytest.approx(reference["radius_m"], rel=steady.STEADY_AGREEMENT)
    assert here["speed_m_s"] == pytest.approx(reference["speed_m_s"], rel=steady.STEADY_AGREEMENT)
    assert coulomb_holds(here)


# --- the sliding rule (physics.sliding) -----------------------------------------------------------------
FAST_ICE = GameConfig(pursuer_speed=3.0, evader_speed=1.5)


def test_the_papers_game_on_good_grip_keeps_the_configured_step():
    physics = PhysicsConfig()
    assert physics.demand(GameConfig())[0] < 0.1
    assert physics.for_game(GameConfig()) == physics and physics.sliding_notice(GameConfig()) is None


def test_where_a_full_lock_circle_slides_refine_steps_finer_and_says_so():
    physics = PhysicsConfig(friction=0.1)
    demand, role = physics.demand(FAST_ICE)
    assert role == "pursuer" and demand == pytest.approx(9.0 * math.tan(0.5) / (0.1 * G))
    resolved = physics.for_game(FAST_ICE)
    step, impratio = physics.sliding_needs(FAST_ICE)
    assert resolved.timestep == pytest.approx(step) and resolved.timestep < physics.timestep
    assert resolved.impratio == max(impratio, physics.impratio)
    assert dataclasses.replace(resolved, timestep=physics.timestep, impratio=physics.impratio) == physics   # nothing else
    assert resolved.substeps(FAST_ICE.control_period) * resolved.timestep == pytest.approx(FAST_ICE.control_period)
    notice = physics.sliding_notice(FAST_ICE)
    assert "physics.sliding" in notice and "\n" not in notice
    with pytest.warns(SlidingNotice, match="physics.sliding"):
        simulator = SingleWorldSimulator(FAST_ICE, physics=physics)          # what a physics game steps
    assert simulator.model.opt.timestep == pytest.approx(resolved.timestep)
    assert simulator.substeps * simulator.timestep == pytest.approx(FAST_ICE.control_period)
    simulator.close()
    with warnings.catch_warnings():
        warnings.simplefilter("error", SlidingNotice)                       # a scene never simulated: no notice
        assert compile_model(physics, FAST_ICE).opt.timestep == physics.timestep


def test_refuse_raises_one_line_naming_the_options_and_allow_keeps_the_step():
    with pytest.raises(ConfigError, match="physics.timestep") as error:
        physics_as_run(PhysicsConfig(friction=0.1, sliding="refuse"), FAST_ICE)
    assert "physics.sliding" in str(error.value) and "\n" not in str(error.value)
    assert physics_as_run(PhysicsConfig(friction=0.1, sliding="allow"), FAST_ICE).timestep == 0.02
    step, impratio = PhysicsConfig(friction=0.1).sliding_needs(FAST_ICE)
    fine = PhysicsConfig(friction=0.1, sliding="refuse", timestep=step, impratio=impratio)
    assert physics_as_run(fine, FAST_ICE) == fine                              # options fine enough are not refused
    with pytest.raises(ConfigError, match="physics.timestep must divide"):    # a step that never fits the period
        physics_as_run(PhysicsConfig(friction=0.1, timestep=0.03), FAST_ICE)


def test_a_bad_sliding_value_is_refused_naming_the_parameter():
    with pytest.raises(ConfigError, match=r"physics.sliding must be one of \['refine', 'refuse', 'allow'\]"):
        PhysicsConfig(sliding="ignore")


# --- the classification, on measures written by hand ----------------------------------------------------
def entry(**changes):
    base = {"spread": 0.0, "residual": 0.0, "slip_deg": 2.0, "wheel_speed_m_s": 1.0, "speed_m_s": 1.0,
            "speed_command": 1.0, "radius_m": 1.83, "radius_ideal_m": 1.83}
    return {**base, **changes}


@pytest.mark.parametrize("changes, expected", [
    ({}, "grip"),
    ({"radius_m": 2.5}, "drift"),
    ({"speed_m_s": 0.8, "wheel_speed_m_s": 0.8}, "drift"),
    ({"slip_deg": 60.0, "wheel_speed_m_s": 3.0}, "spin-out"),
    ({"slip_deg": 60.0, "wheel_speed_m_s": 1.0, "radius_m": 2.5}, "drift"),   # sideways, the wheels rolling with the car
    ({"spread": 0.2}, "unsteady"),
    ({"residual": 0.5}, "unsteady"),                                  # off its circle
    ({"residual": 0.3, "slip_deg": 60.0, "wheel_speed_m_s": 3.0}, "spin-out"),   # a doughnut whose centre wanders
    ({"spread": 0.2, "slip_deg": 60.0, "wheel_speed_m_s": 3.0}, "unsteady"),
])
def test_each_steady_state_class_is_named_from_its_measures(changes, expected):
    assert steady.classify(entry(**changes)) == expected


def test_a_drive_outside_its_domain_is_refused_naming_the_field():
    with pytest.raises(ConfigError, match="Drive.role"):
        D("chaser", 0.4, 1.0, 0.3)
    with pytest.raises(ConfigError, match="Drive.friction"):
        D("pursuer", 0.0, 1.0, 0.3)
    with pytest.raises(ConfigError, match="Drive.force_limit"):
        D("pursuer", 0.4, 1.0, 0.3, force_limit=-5.0)


# --- the whole grid (slow, steady_grid: about 20 min on 2 cores; CI leaves it to `pe-mujoco models --part steady`)
@pytest.mark.slow
@pytest.mark.steady_grid
def test_on_the_whole_grid_the_default_as_run_gives_the_converged_steady_state():
    from pe_mujoco.study.studies import fidelity
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SlidingNotice)
        table = fidelity.steady_table({"default": PhysicsConfig()})
    row = table["models"]["default"]
    assert row["wrong"] == 0 and row["refused"] == 0, [p for p in row["points"] if not p["right"]]
    for point in table["reference"]["points"]:
        if point["class"] in ("grip", "drift", "spin-out"):
            assert coulomb_holds(point)
