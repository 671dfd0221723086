"""`pe-mujoco bench --first-run`: the README's main command twice, the first time with an empty numba
cache; checked with a stub command (no timing assertions), and once for real (slow)."""
import os
import sys

import pytest

from pe_mujoco import cli
from pe_mujoco.study.bench import first_run

# The stub stands for `reproduce`: it checks that it gets a fresh --out and the one shared, fresh
# NUMBA_CACHE_DIR (empty the first time, holding what the first run compiled the second time).
STUB = """
import os, pathlib, sys
cache, out, log = pathlib.Path(os.environ["NUMBA_CACHE_DIR"]), pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2])
assert not out.exists(), "each run gets an --out of its own"
out.mkdir()
index = cache / "pe_mujoco" / "kernel.nbi"
if index.exists():
    run = "second"
else:
    assert not any(cache.iterdir()), "the first run starts from an empty cache"
    index.parent.mkdir()
    index.write_text("compiled")
    run = "first"
with log.open("a") as handle:
    handle.write(f"{run} {cache} {out}\\n")
"""


def test_both_runs_share_one_fresh_cache_and_get_their_own_out(tmp_path):
    log = tmp_path / "log"
    before = os.environ.get("NUMBA_CACHE_DIR")
    figures = first_run.measure("quick", command=lambda out: [sys.executable, "-c", STUB, out, log])
    runs = [line.split() for line in log.read_text().splitlines()]
    assert [r[0] for r in runs] == ["first", "second"]
    assert runs[0][1] == runs[1][1] and runs[0][2] != runs[1][2]
    assert not os.path.exists(runs[0][1])                               # the temporary cache is gone afterwards
    assert os.environ.get("NUMBA_CACHE_DIR") == before                   # and this process's environment untouched
    assert figures["kernels_cached"] == 1 and figures["first_s"] > 0 and figures["second_s"] > 0
    assert figures["ratio"] == pytest.approx(figures["first_s"] / figures["second_s"])
    assert figures["target_ratio"] == 2.0 and figures["scale"] == "quick"


def test_a_failing_run_is_an_error_naming_it():
    with pytest.raises(RuntimeError, match=r"the first run failed \(status 1\): boom"):
        first_run.measure(command=lambda out: [sys.executable, "-c", "import sys; sys.exit('boom')"])
    with pytest.raises(ValueError, match="scale must be one of"):
        first_run.measure("huge", command=lambda out: pytest.fail("ran with a bad scale"))
    with pytest.raises(RuntimeError, match="wrote no compiled kernel"):     # a first run that compiled nothing
        first_run.measure(command=lambda out: [sys.executable, "-c", "pass"])


def test_the_command_is_the_readme_one():
    assert first_run.reproduce_command("runs/x")[1:] == ["-m", "pe_mujoco", "reproduce", "--out", "runs/x"]
    assert first_run.reproduce_command("runs/x", "quick", ("--no-video",))[-3:] == ["--scale", "quick", "--no-video"]


def test_the_summary_line():
    line = first_run.summary_line({"first_s": 35.12, "second_s": 24.0, "ratio": 35.12 / 24.0, "target_ratio": 2.0,
                                   "scale": "paper", "kernels_cached": 20})
    assert line == ("first run of `pe-mujoco reproduce`: 35.1 s (numba compile included, 20 kernels cached), second 24.0 s: "
                    "1.46x (target <= 2x)")
    slow = first_run.summary_line({"first_s": 50.0, "second_s": 20.0, "ratio": 2.5, "target_ratio": 2.0, "scale": "quick",
                                   "kernels_cached": 3})
    assert "`pe-mujoco reproduce --scale quick`" in slow and slow.endswith("(target <= 2x: ABOVE the target)")


def test_bench_first_run_measures_only_that(monkeypatch, capsys):
    calls = []
    monkeypatch.setattr(first_run, "measure", lambda scale, **kw: calls.append(scale) or {
        "first_s": 3.0, "second_s": 2.0, "ratio": 1.5, "target_ratio": 2.0, "scale": scale, "kernels_cached": 5})
    from pe_mujoco.study.bench import speed as bench
    monkeypatch.setattr(bench, "run_bench", lambda *a, **k: pytest.fail("the whole bench ran"))
    assert cli.main(["bench", "--first-run", "--scale", "quick", "--quiet"]) == 0
    assert calls == ["quick"]
    assert capsys.readouterr().out.strip() == ("first run of `pe-mujoco reproduce --scale quick`: 3.0 s (numba compile "
                                               "included, 5 kernels cached), second 2.0 s: 1.50x (target <= 2x)")
    for argv, message in ((["--seed", "3"], "drop --seed"), (["--set", "qlambda.episodes=2"], "drop --set"),
                          (["--scale", "huge"], "scale must be one of")):
        assert cli.main(["bench", "--first-run", *argv]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], err
    assert calls == ["quick"]


@pytest.mark.slow
def test_the_real_first_run_at_the_quick_scale():
    figures = first_run.measure("quick", extra=("--no-video",))
    assert figures["kernels_cached"] > 5                   # numba wrote its kernels under NUMBA_CACHE_DIR
    assert figures["first_s"] > 0 and figures["second_s"] > 0
