"""The one training driver: each trainer against the learn/ functions it composes, its random
streams, checkpoints, resume and timings; the technique table and the result keys."""
import dataclasses
import shutil

import numpy as np
import pytest

from pe_mujoco import preset
from pe_mujoco.core.config import EVADER, PURSUER, ConfigError, with_overrides
from pe_mujoco.learn import qlambda, qlbgfc, reward_ga
from pe_mujoco.study.pipeline import driver
from pe_mujoco.study.pipeline import techniques as tech
from pe_mujoco.study.runs.checkpoint import Checkpoint, CheckpointMismatch

TINY = {"qlambda.episodes": 6, "qlambda.max_plays": 200, "stage1.iterations": 4, "stage1.population": 8, "stage1.plays": 60,
        "stage2.iterations": 25, "stage2.population": 6, "stage2.plays": 60, "reward_ga.iterations": 12,
        "reward_ga.population": 6, "reward_ga.plays": 60}


def tiny(seed=2, mode="kinematic", **extra):
    return with_overrides(preset("quick", seed=seed, mode=mode), {**TINY, **extra})


def assert_same_ga(a, b):
    for role in (PURSUER, EVADER):
        np.testing.assert_array_equal(a.populations[role], b.populations[role])
    np.testing.assert_array_equal(a.best_fitness, b.best_fitness)
    np.testing.assert_array_equal(a.starts, b.starts)


def test_qlbgfc_is_phase1_stage1_stage2_on_one_stream_seeded_by_the_seed():
    config = tiny()
    result = driver.train("qlbgfc", config)
    rng = np.random.default_rng(config.seed)                # the documented stream, composed by hand
    phase1 = qlambda.train(config.game, config.qlambda, rng)
    s1 = qlbgfc.stage1([phase1.lookup_table(PURSUER), phase1.lookup_table(EVADER)], config.game, config.stage1, rng)
    s2 = qlbgfc.stage2(s1, config.game, config.stage2, rng)
    for role in (PURSUER, EVADER):
        np.testing.assert_array_equal(result.phase1.q_tables[role], phase1.q_tables[role])
        np.testing.assert_array_equal(result.stage1.populations[role], s1.populations[role])
    assert_same_ga(result.stage2, s2)
    assert set(result.learning_time_s) == {"phase1", "stage1", "stage1_validation", "stage2"}
    assert all(seconds > 0 for seconds in result.learning_time_s.values())
    assert result.techniques == ("qlambda", "qlbgfc")


def test_qlambda_alone_is_qlbgfcs_phase1_and_reward_ga_has_its_own_stream():
    config = tiny()
    alone = driver.train("qlambda", config)
    both = driver.train("qlbgfc", config)
    for role in (PURSUER, EVADER):
        np.testing.assert_array_equal(alone.phase1.q_tables[role], both.phase1.q_tables[role])
    assert set(alone.learning_time_s) == {"phase1"} and alone.stage2 is None
    baseline = driver.train("reward_ga", config)
    expected = reward_ga.train(config.game, config.reward_ga, np.random.default_rng([config.seed, 1]))
    assert_same_ga(baseline.reward_ga, expected)
    assert set(baseline.learning_time_s) == {"reward_ga"}
    # a technique's result does not depend on which others ran, nor on their order
    together = driver.train_all(["reward_ga", "qlbgfc", "qlambda"], config)
    assert list(together) == ["qlbgfc", "reward_ga"]
    assert_same_ga(together["reward_ga"].reward_ga, expected)
    assert_same_ga(together["qlbgfc"].stage2, both.stage2)
    # another seed is another stream
    other = driver.train("qlambda", tiny(seed=3))
    assert not np.array_equal(other.phase1.q_tables[PURSUER], alone.phase1.q_tables[PURSUER])


class Interrupt(Exception):
    pass


@pytest.mark.parametrize("trainer, stage", [("qlbgfc", "stage2"), ("reward_ga", "reward_ga")])
def test_an_interrupted_training_resumes_to_the_uninterrupted_result(tmp_path, monkeypatch, trainer, stage):
    config = tiny()
    uninterrupted = driver.train(trainer, config, tmp_path / "whole")
    original_save = Checkpoint.save

    def save_then_stop(self, name, rng, arrays=None, **meta):        # stop right after the first partial GA checkpoint
        original_save(self, name, rng, arrays, **meta)
        if name == stage and not meta["done"]:
            raise Interrupt
    monkeypatch.setattr(Checkpoint, "save", save_then_stop)
    with pytest.raises(Interrupt):
        driver.train(trainer, config, tmp_path / "cut")
    monkeypatch.setattr(Checkpoint, "save", original_save)
    saved, meta = Checkpoint(tmp_path / "cut").load(stage, np.random.default_rng(0))
    assert meta["iterations_done"] == 10 and not meta["done"]

    def must_not_run(*args, **kwargs):
        raise AssertionError("a finished stage was run again on resume")
    monkeypatch.setattr(qlambda, "train", must_not_run)
    monkeypatch.setattr(qlbgfc, "stage1", must_not_run)
    resumed = driver.train(trainer, config, tmp_path / "cut", resume=True)
    assert_same_ga(getattr(resumed, stage), getattr(uninterrupted, stage))
    assert getattr(resumed, stage).iterations_done == getattr(config, stage).iterations
    assert set(resumed.learning_time_s) == set(uninterrupted.learning_time_s)
    # a finished checkpoint is reused as it is, with the seconds it recorded
    again = driver.train(trainer, config, tmp_path / "cut", resume=True)
    assert again.learning_time_s == resumed.learning_time_s
    assert_same_ga(getattr(again, stage), getattr(uninterrupted, stage))


def test_checkpoints_are_written_after_each_stage_and_every_ten_iterations(tmp_path, monkeypatch):
    written = []
    original_save = Checkpoint.save

    def record(self, name, rng, arrays=None, **meta):
        written.append((name, meta.get("iterations_done"), meta.get("done")))
        original_save(self, name, rng, arrays, **meta)
    monkeypatch.setattr(Checkpoint, "save", record)
    driver.train("qlbgfc", tiny(), tmp_path)
    assert written == [("phase1", None, None), ("stage1", None, None), ("stage2", 10, False), ("stage2", 20, False),
                       ("stage2", 25, True)]
    assert sorted(p.name for p in tmp_path.glob("*.npz")) == ["phase1.npz", "stage1.npz", "stage2.npz"]


def test_resume_refuses_a_checkpoint_of_another_configuration_but_not_of_another_thread_count(tmp_path):
    config = tiny()
    driver.train("qlbgfc", config, tmp_path)
    for changed in (with_overrides(config, {"stage2.iterations": 30}), dataclasses.replace(config, seed=5),
                    with_overrides(config, {"game.capture_radius": 0.2}), dataclasses.replace(config, mode="physics")):
        with pytest.raises(CheckpointMismatch, match="another configuration"):
            driver.train("qlbgfc", changed, tmp_path, resume=True)
    threads = driver.train("qlbgfc", with_overrides(config, {"physics.threads": 1}), tmp_path, resume=True)
    assert_same_ga(threads.stage2, driver.train("qlbgfc", config).stage2)


def test_without_resume_the_checkpoints_are_discarded_and_training_starts_over(tmp_path, monkeypatch):
    config = tiny()
    driver.train("qlambda", config, tmp_path)
    calls = []
    original = qlambda.train
    monkeypatch.setattr(qlambda, "train", lambda *a, **k: calls.append(1) or original(*a, **k))
    driver.train("qlambda", config, tmp_path, resume=True)
    assert calls == []                                       # reused
    driver.train("qlambda", with_overrides(config, {"qlambda.episodes": 7}), tmp_path, resume=False)
    assert calls == [1]                                      # no mismatch error: the old one was discarded
    assert Checkpoint(tmp_path).load("phase1", np.random.default_rng(0))[0]["q_norm"].shape == (7, 2)


def test_the_driver_passes_the_physics_options_to_the_simulator():
    config = tiny(mode="physics", **{"qlambda.episodes": 1, "qlambda.max_plays": 20, "physics.timestep": 0.03})
    with pytest.raises(ConfigError, match="physics.timestep"):
        driver.train("qlambda", config)                      # 0.03 s does not divide T = 0.1 s
    config = tiny(mode="physics", **{"qlambda.episodes": 2, "qlambda.max_plays": 20})
    result = driver.train("qlambda", config)
    assert result.mode == "physics" and result.phase1.episode_plays.sum() > 0


def test_unknown_trainer_and_policies_of_a_result():
    with pytest.raises(ValueError, match="must be one of"):
        driver.train("classical", tiny())
    config = tiny()
    trained = driver.train_all(tech.LEARNED, config)
    for name in tech.NAMES:
        pursuer, evader = driver.policies_of(name, trained, config)
        assert pursuer.role == PURSUER and evader.role == EVADER
    with pytest.raises(ValueError, match="holds"):
        trained["reward_ga"].policies("qlbgfc", config)


def test_saved_policies_of_each_trainer(tmp_path):
    config = tiny()
    names = {trainer: sorted(p.name for p in driver.train(trainer, config).save_policies(tmp_path / trainer, config))
             for trainer in tech.TRAINERS}
    assert names["qlambda"] == ["qlambda_evader.json", "qlambda_pursuer.json"]
    assert names["qlbgfc"] == ["qlambda_evader.json", "qlambda_pursuer.json", "qlbgfc_evader.json", "qlbgfc_pursuer.json",
                               "stage1_evader.json", "stage1_pursuer.json"]
    assert names["reward_ga"] == ["reward_ga_evader.json", "reward_ga_pursuer.json"]
    shutil.rmtree(tmp_path)


def test_technique_table_and_keys():
    assert tech.NAMES == ("classical", "qlambda", "reward_ga", "qlbgfc")
    assert tech.LEARNED == ("qlambda", "reward_ga", "qlbgfc")
    assert tech.trainers_for(["qlambda"]) == ["qlambda"]
    assert tech.trainers_for(["qlbgfc", "qlambda"]) == ["qlbgfc"]
    assert tech.trainers_for(tech.NAMES) == ["qlbgfc", "reward_ga"]
    assert tech.trainer_of("qlambda", ["qlambda", "reward_ga"]) == "qlambda"
    assert tech.trainer_of("qlambda", tech.NAMES) == "qlbgfc"
    with pytest.raises(ValueError, match="unknown technique"):
        tech.trainers_for(["magic"])
    assert tech.matchup_key("qlbgfc", "classical") == "qlbgfc_vs_classical"
    assert tech.parse_matchup_key("reward_ga_vs_qlambda") == ("reward_ga", "qlambda")
    assert tech.controller_key("qlbgfc", "physics") == "qlbgfc@physics"
    assert tech.controller_key("classical", "physics") == "classical"
    assert tech.parse_controller_key("reward_ga@kinematic") == ("reward_ga", "kinematic")
    assert tech.parse_controller_key("classical") == ("classical", None)
    with pytest.raises(ValueError):
        tech.controller_key("qlambda")
