"""The command line and saved policies, as a user meets them."""
import json
import subprocess
import sys

import numpy as np
import pytest

from pe_mujoco import GameConfig
from pe_mujoco.control.policies import FuzzyPolicy, LookupTablePolicy
from pe_mujoco.control.policy_files import PolicyFileError, load_policy, save_controller, save_lookup_table
from pe_mujoco.core.config import EVADER, PURSUER, QLambdaConfig
from pe_mujoco.core.files import _atomic_write, read_json, read_npz, write_json, write_npz


def cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "pe_mujoco", *args], capture_output=True, text=True, cwd=cwd, timeout=300)


def test_play_classical_prints_the_capture_time_and_writes_the_plot(tmp_path):
    result = cli("play", "--pursuer", "classical", "--evader", "classical", "--start", "6", "7", "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    assert "captured at 18.36 s" in result.stdout
    assert (tmp_path / "paths.png").stat().st_size > 1000
    assert json.loads((tmp_path / "play.json").read_text())["capture_time_s"]["kinematic"] == pytest.approx(18.358, abs=1e-3)
    assert np.load(tmp_path / "trajectory.npz")["kinematic"].shape[1:] == (2, 3)


def test_play_reports_an_escape_as_an_escape():
    result = cli("play", "--evader", "sharp-turn", "--max-plays", "2000")
    assert result.returncode == 0, result.stderr
    assert "evader escaped" in result.stdout


@pytest.mark.parametrize("args, message", [
    (["play", "--pursuer", "genius"], "unknown policy 'genius'"),
    (["play", "--pursuer", "sharp-turn"], "evader strategy"),
    (["play", "--mode", "ideal"], "mode must be one of"),
    (["reproduce", "--scale", "huge", "--out", "x"], "scale must be one of"),
    (["reproduce", "--set", "game.pursuer_speed=-1", "--out", "x"], "pursuer_speed"),
    (["play", "--set", "nonsense"], "KEY=VALUE"),
])
def test_user_errors_print_one_line_and_exit_non_zero(args, message, tmp_path):
    result = cli(*args, cwd=tmp_path)
    assert result.returncode == 2
    assert message in result.stderr
    assert "Traceback" not in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1


def subcommands():
    """Every subcommand of the real parser, so that a new one is covered without editing this test."""
    import argparse

    from pe_mujoco.cli import build_parser
    actions = [a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    assert len(actions) == 1
    return sorted(actions[0].choices)


def test_every_subcommand_is_found():
    assert set(subcommands()) >= {"reproduce", "play", "compare", "sweep", "bench"}


@pytest.mark.parametrize("command", subcommands())
def test_help_exits_zero_and_shows_an_example_that_parses(command):
    import shlex

    from pe_mujoco.cli import build_parser
    result = cli(command, "--help")
    assert result.returncode == 0, result.stderr
    examples = [line.split("example:", 1)[1].strip() for line in result.stdout.splitlines() if "example:" in line]
    assert examples, f"`pe-mujoco {command} --help` shows no example"
    argv = shlex.split(examples[0])
    assert argv[:2] == ["pe-mujoco", command], examples[0]
    build_parser().parse_args(argv[1:])                  # the example is a valid command line (exit 2 otherwise)


def test_saved_policies_load_back_and_steer_identically(tmp_path, rng):
    game = GameConfig()
    params = np.concatenate([rng.uniform(-1, 1, 6), rng.uniform(0.2, 1, 6), rng.uniform(-0.5, 0.5, 9)])
    save_controller(tmp_path / "p.json", PURSUER, params, game, "qlbgfc")
    loaded = load_policy(str(tmp_path / "p.json"), PURSUER, game)
    assert isinstance(loaded, FuzzyPolicy)
    np.testing.assert_array_equal(loaded.params, params)
    steering = rng.uniform(-1, 1, 121)
    save_lookup_table(tmp_path / "q.json", EVADER, steering, np.zeros((121, 21)), game, QLambdaConfig())
    table = load_policy(str(tmp_path / "q.json"), EVADER, game)
    assert isinstance(table, LookupTablePolicy)
    np.testing.assert_array_equal(table.greedy_steering, steering)


def test_corrupt_or_foreign_policy_files_give_clear_errors(tmp_path):
    game = GameConfig()
    save_controller(tmp_path / "p.json", PURSUER, np.full(21, 0.3), game, "qlbgfc")
    text = (tmp_path / "p.json").read_text()
    (tmp_path / "cut.json").write_text(text[: len(text) // 2])
    with pytest.raises(PolicyFileError, match="not valid JSON"):
        load_policy(str(tmp_path / "cut.json"), PURSUER, game)
    with pytest.raises(PolicyFileError, match="steers the pursuer"):
        load_policy(str(tmp_path / "p.json"), EVADER, game)
    data = json.loads(text)
    data["format_version"] = 99
    write_json(tmp_path / "v99.json", data)
    with pytest.raises(PolicyFileError, match="format version 99"):
        load_policy(str(tmp_path / "v99.json"), PURSUER, game)
    write_json(tmp_path / "other.json", {"hello": 1})
    with pytest.raises(PolicyFileError, match="not a pe-mujoco policy"):
        load_policy(str(tmp_path / "other.json"), PURSUER, game)
    with pytest.warns(UserWarning, match="other game parameters"):
        load_policy(str(tmp_path / "p.json"), PURSUER, GameConfig(pursuer_speed=2.0))


def _sb3_file(tmp_path, **changes) -> str:
    """A hand-made policy file of kind sb3: one tanh hidden layer of 3 units on the 4 relative inputs."""
    rng = np.random.default_rng(0)
    data = {"format": "pe-mujoco-policy", "format_version": 1, "kind": "sb3", "role": "pursuer",
            "game": json.loads(json.dumps(GameConfig().__dict__)), "technique": "ppo", "observation": "relative",
            "normalize_actions": True, "activation": "tanh",
            "layers": [{"weight": rng.normal(size=(3, 4)).tolist(), "bias": [0.1, -0.2, 0.3]},
                       {"weight": rng.normal(size=(1, 3)).tolist(), "bias": [0.05]}],
            "obs_normalization": {"mean": [0.0, 0.0, 5.0, 0.0], "var": [1.0, 4.0, 9.0, 1.0], "epsilon": 1e-8, "clip": 10.0}}
    for key, value in changes.items():
        node, *path = key.split(".")
        if not path:
            data[node] = value
        else:
            data[node][int(path[0]) if path[0].isdigit() else path[0]] = value
    write_json(tmp_path / "sb3.json", data)
    return str(tmp_path / "sb3.json")


def test_an_sb3_policy_file_plays_its_actor_by_hand(tmp_path):
    """The loaded actor is the MLP of the file, evaluated here by hand on one observation."""
    from pe_mujoco.core.game import BatchedGame
    path = _sb3_file(tmp_path)
    data = read_json(tmp_path / "sb3.json")
    game = BatchedGame(GameConfig(), 1, "kinematic")
    obs = game.reset(np.array([[4.0, 3.0, 0.5]]), max_plays=5)
    x = np.array([obs.delta[0, 0], obs.delta_rate[0, 0], obs.distance[0],
                  (obs.poses[0, 1, 2] - obs.poses[0, 0, 2] + np.pi) % (2 * np.pi) - np.pi])
    norm = data["obs_normalization"]
    x = np.clip((x - np.array(norm["mean"])) / np.sqrt(np.array(norm["var"]) + 1e-8), -10, 10)
    hidden = np.tanh(np.array(data["layers"][0]["weight"]) @ x + data["layers"][0]["bias"])
    action = float(np.clip(np.array(data["layers"][1]["weight"]) @ hidden + data["layers"][1]["bias"], -1, 1)[0])
    assert load_policy(path, PURSUER, GameConfig())(obs)[0] == pytest.approx(action * GameConfig().pursuer_steer_limit, abs=1e-12)


@pytest.mark.parametrize("change, field", [
    ({"layers": "none"}, "'layers'"),
    ({"layers": []}, "'layers'"),
    ({"layers.0": {"weight": [[1.0]]}}, r"layers\[0\]"),
    ({"layers.0": {"weight": "w", "bias": [0.0, 0.0, 0.0]}}, r"layers\[0\]\.weight"),
    ({"layers.1": {"weight": [[1.0, 2.0, float("nan")]], "bias": [0.0]}}, r"layers\[1\]\.weight"),
    ({"layers.1": {"weight": [[1.0, 2.0]], "bias": [0.0]}}, "'layers'"),             # does not chain onto 3 units
    ({"activation": "sigmoid"}, "'activation'"),
    ({"observation": None}, "'observation'"),
    ({"normalize_actions": "yes"}, "'normalize_actions'"),
    ({"obs_normalization": [1, 2]}, "'obs_normalization'"),
    ({"obs_normalization.mean": [0.0, 0.0]}, r"obs_normalization\.mean"),             # 2 means for 4 inputs
    ({"obs_normalization.var": {"a": 1}}, r"obs_normalization\.var"),
    ({"obs_normalization.clip": -1}, r"obs_normalization\.clip"),
])
def test_a_malformed_sb3_policy_file_is_a_policy_file_error_naming_the_file_and_field(tmp_path, change, field):
    path = _sb3_file(tmp_path, **change)
    with pytest.raises(PolicyFileError, match=field) as raised:
        load_policy(path, PURSUER, GameConfig())
    assert "sb3.json" in str(raised.value)


class WriteFailed(Exception):
    pass


def test_a_write_that_fails_part_way_keeps_the_earlier_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "r.json"
    write_json(path, {"run": 1})
    before = path.read_bytes()
    seen = {}

    def write_then_fail(stream):
        stream.write(b'{"run": 2, "partial": [1, 2, 3')            # half a JSON document...
        stream.flush()
        seen["files"] = {p.name: p.stat().st_size for p in tmp_path.iterdir()}
        raise WriteFailed("disk full")                              # ...then the writer dies

    with pytest.raises(WriteFailed):
        _atomic_write(path, write_then_fail)
    temporaries = [name for name in seen["files"] if name != "r.json"]
    assert len(temporaries) == 1 and seen["files"][temporaries[0]] > 0     # bytes really were written somewhere
    assert path.read_bytes() == before and read_json(path) == {"run": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]


class ExplodesWhenPickled:
    def __reduce__(self):
        raise WriteFailed("cannot serialize")


def test_an_npz_that_fails_mid_serialization_keeps_the_earlier_file(tmp_path):
    path = tmp_path / "c.npz"
    write_npz(path, q=np.arange(6.0))
    before = path.read_bytes()
    big = np.random.default_rng(0).random(200_000)                  # written to the stream before the failure
    with pytest.raises(WriteFailed):
        write_npz(path, a=big, b=np.array([ExplodesWhenPickled()], dtype=object))
    assert path.read_bytes() == before
    np.testing.assert_array_equal(read_npz(path)["q"], np.arange(6.0))
    assert [p.name for p in tmp_path.iterdir()] == ["c.npz"]
