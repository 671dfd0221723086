"""The model's fidelity bounds (pe_mujoco.study.studies.fidelity, `pe-mujoco models`): the default model keeps
every bound at the paper's speeds, and the bounds can fail."""
import math

import numpy as np
import pytest

from pe_mujoco.core.config import PHYSICS_PRESETS, SLIDING_STEPS, GameConfig, PhysicsConfig
from pe_mujoco.study import metrics
from pe_mujoco.study.reports.models import table_markdown
from pe_mujoco.study.studies import fidelity


def test_the_circle_fit_recovers_a_known_circle():
    angle = np.linspace(0.0, 4.0, 50)
    xy = np.c_[3.0 + 2.5 * np.cos(angle), -1.0 + 2.5 * np.sin(angle)]
    assert metrics.fitted_circle_radius(xy) == pytest.approx(2.5, rel=1e-12)


def test_a_car_that_hardly_moves_gets_a_tiny_radius_rather_than_an_error():
    """r^2 of the fit is the mean squared distance from the fitted centre, k + cx^2 + cy^2: 200 m
    from the origin (where the regimes probe drives) and 1 micrometre across, rounding takes it below
    0 for some tracks, which the fit clamps to 0 (an unclamped square root raised a math domain error)."""
    below_zero = 0
    for seed in range(20):
        angle = np.random.default_rng(seed).uniform(0.0, 2 * np.pi, 40)
        xy = np.c_[200.0 + 1e-6 * np.cos(angle), 200.0 + 1e-6 * np.sin(angle)]
        a = np.c_[2 * xy[:, 0], 2 * xy[:, 1], np.ones(len(xy))]
        cx, cy, k = np.linalg.lstsq(a, (xy ** 2).sum(axis=1), rcond=None)[0]
        below_zero += k + cx * cx + cy * cy < 0
        assert 0.0 <= metrics.fitted_circle_radius(xy) < 1e-3
    assert below_zero > 0                                   # the case the clamp is for does occur


def test_the_default_model_keeps_every_bound_at_the_papers_speeds():
    measured = fidelity.measure_fidelity(PhysicsConfig())
    assert measured["holds"] == {"radius": True, "full_lock": True, "open_loop": True, "capture": True}
    assert measured["radius"] < 0.01 and measured["full_lock"] < 0.02
    times = measured["capture_times"]        # the classical pair captures in both modes, within 1 s
    assert times["kinematic"] == pytest.approx(18.36, abs=0.01)        # the ideal capture from (6, 7), as reproduce prints
    assert abs(times["physics"] - times["kinematic"]) <= 1.0
    assert measured["capture_outcomes"] == {"kinematic": "captured", "physics": "captured"}


def test_a_coarser_step_with_the_stiff_servos_breaks_the_open_loop_bound():
    coarse = PhysicsConfig.preset("exact", timestep=0.02)      # measured 1.2 m: the bound can fail
    gaps = fidelity.open_loop_gaps(GameConfig(), coarse, sequences=16)
    assert np.median(gaps) > fidelity.BOUNDS["open_loop"]


def test_the_table_changes_one_option_at_a_time_from_the_exact_preset():
    models = fidelity.table_models()
    exact = PhysicsConfig.preset("exact")
    assert models["exact (preset)"] == exact and list(models)[-1].startswith("default")
    assert list(fidelity.refined_models()) == ["default as refined up to 1.5 μg (2 ms, impratio 10)",
                                               "default as refined up to 2.3 μg (0.5 ms, impratio 10)",
                                               "default as refined above 2.3 μg (0.125 ms, impratio 10)"]
    assert [m.timestep for m in fidelity.refined_models().values()] == [step for _, step, _ in SLIDING_STEPS[1:]]
    changes = {name: {f for f in PhysicsConfig.__dataclass_fields__ if getattr(physics, f) != getattr(exact, f)}
               for name, physics in models.items()}
    combined = {"solver 10 iterations, tol 1e-6": 2, "solver 3 iterations, tol 1e-4": 2, "20 ms + impratio 1": 2,
                "default (20 ms, impratio 1, servos 200/12)": 4,
                **{name: 3 for name in fidelity.refined_models()}}      # the default's step and impratio
    for name, changed in changes.items():
        assert len(changed) == (0 if name == "exact (preset)" else combined.get(name, 1)), (name, changed)
    assert set(PHYSICS_PRESETS["exact"]) <= set(PhysicsConfig.__dataclass_fields__)


def test_json_ready_turns_a_failed_measurement_into_null():
    cleaned = fidelity._json_ready({"radius": math.inf, "capture_times": {"physics": math.nan}, "holds": {"radius": False}})
    assert cleaned == {"radius": None, "capture_times": {"physics": None}, "holds": {"radius": False}}


def test_the_models_command_prints_the_table_and_writes_it(tmp_path, monkeypatch, capsys):
    import json

    from pe_mujoco import cli
    monkeypatch.setattr(fidelity, "table_models", lambda: {"exact (preset)": PhysicsConfig.preset("exact"),
                                                           "default": PhysicsConfig()})
    assert cli.main(["models", "--part", "bounds", "--out", str(tmp_path / "models"), "--rounds", "1", "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "| exact (preset) | 10 |" in printed and "| default | 5 |" in printed
    saved = json.loads((tmp_path / "models" / "results.json").read_text())
    assert [row["name"] for row in saved["rows"]] == ["exact (preset)", "default"]
    assert saved["rows"][1]["physics"]["timestep"] == 0.02 and saved["rows"][1]["holds"] is True
    assert (tmp_path / "models" / "table.md").read_text() == printed.split("models: ")[0]


def test_the_models_command_refuses_bad_rounds_in_one_line(capsys):
    from pe_mujoco import cli
    assert cli.main(["models", "--rounds", "0"]) == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert len(error) == 1 and "--rounds" in error[0]


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
def test_a_model_whose_worlds_fail_has_no_cost_and_a_failure_is_not_an_escape():
    diverging = PhysicsConfig.preset("exact", solver_iterations=3, solver_tolerance=1e-4)   # its worlds diverge
    costs = fidelity.model_costs({"exact": PhysicsConfig.preset("exact"), "diverging": diverging},
                                 population=4, plays=100, rounds=1)          # they diverge after about 55 plays
    assert costs["exact"]["worlds_failed"] is False and costs["exact"]["game_plays_per_s"] > 0
    assert costs["diverging"]["worlds_failed"] is True and costs["diverging"]["game_plays_per_s"] is None
    holds = {name: False for name in fidelity.BOUNDS}
    failed = {name: None for name in fidelity.BOUNDS}
    rows = [{"name": "diverging", "substeps": 10, "game_plays_per_s": None, "cost_ratio": None, "holds": False,
             "bounds": {**failed, "capture_outcomes": {"kinematic": "captured", "physics": "failed"}, "holds": holds}},
            {"name": "escaping", "substeps": 10, "game_plays_per_s": 5000.0, "cost_ratio": 1.2, "holds": False,
             "bounds": {**failed, "capture_outcomes": {"kinematic": "captured", "physics": "escaped"}, "holds": holds}}]
    lines = table_markdown({"rows": rows, "reference": "exact"}).splitlines()
    assert lines[2].startswith("| diverging | 10 | – (worlds failed) | – | failed ✗")
    assert lines[2].endswith("| failed ✗ | no |")
    assert lines[3].startswith("| escaping | 10 | 5,000 | 1.20 | failed ✗") and lines[3].endswith("| no capture ✗ | no |")


def test_the_models_command_measures_steady_states_against_the_converged_reference(tmp_path, monkeypatch, capsys):
    import json

    from pe_mujoco import cli
    from pe_mujoco.core import steady
    one_point = {"friction": (0.1,), "speed_scale": (4,), "steer": (0.3,), "force_limit": (None,)}
    monkeypatch.setattr(steady, "GRID", one_point)
    monkeypatch.setattr(fidelity, "steady_models", lambda: {"kept at 20 ms": PhysicsConfig(sliding="allow"),
                                                            "refused": PhysicsConfig(sliding="refuse")})
    assert cli.main(["models", "--part", "steady", "--out", str(tmp_path / "steady"), "--quiet"]) == 0
    printed = capsys.readouterr().out
    saved = json.loads((tmp_path / "steady" / "results.json").read_text())["steady"]
    reference = {p["role"]: p for p in saved["reference"]["points"]}
    assert saved["reference"]["physics"]["timestep"] == PHYSICS_PRESETS["converged"]["timestep"]
    assert reference["pursuer"]["class"] == "spin-out"          # at 4 m/s, u = 0.3 on ice (tests/test_steady.py)
    refused = saved["models"]["refused"]
    assert refused["refused"] == 2 and refused["right"] == refused["wrong"] == 0      # refused: neither right nor wrong
    assert saved["models"]["kept at 20 ms"]["count"] == 2
    assert "| refused | – | 0 | 0 | 2 |" in printed and "| pursuer | 0.1 | 0.3 | unlimited | spin 1.0" in printed
    assert "first wrong at the rule's demand" in printed and saved["reference"]["points"][0]["rule_demand_over_mu_g"] == pytest.approx(
        16 * math.tan(0.5) / (0.1 * 9.81))                     # the pursuer's full lock at 4 m/s on mu = 0.1


def test_steady_errors_name_the_least_demand_at_which_a_model_is_wrong():
    def point(kind, radius, demand):
        return {"role": "pursuer", "friction": 0.4, "speed_command": 4.0, "steer": 0.5, "force_limit": None,
                "class": kind, "radius_m": radius, "speed_m_s": 3.0, "rule_demand_over_mu_g": demand}
    reference = [point("grip", 1.83, 0.5), point("drift", 4.4, 1.2), point("drift", 4.4, 2.2), point("spin-out", 1.2, 4.0)]
    model = [point("grip", 1.83, 0.5), point("drift", 4.3, 1.2), point("drift", 3.9, 2.2), point("drift", 9.5, 4.0)]
    errors = fidelity.steady_errors(model, reference)
    assert [row["right"] for row in errors["points"]] == [True, True, False, False]    # 2.3% off; 11% off; another kind
    assert errors["wrong_from_demand"] == 2.2 and errors["right"] == 2 and errors["wrong"] == 2
    assert fidelity.steady_errors(reference, reference)["wrong_from_demand"] is None


def test_the_models_command_refuses_a_bad_part_and_a_check_without_steady_states(capsys):
    from pe_mujoco import cli
    assert cli.main(["models", "--part", "steadiness"]) == 2
    assert cli.main(["models", "--part", "bounds", "--check"]) == 2
    errors = capsys.readouterr().err.strip().splitlines()
    assert len(errors) == 2 and "--part must be one of" in errors[0] and "--check" in errors[1]
