"""`pe-mujoco bench --first-run`: how much longer the README's main command takes on a fresh
install, where numba compiles its kernels (``@njit(cache=True)``) before the first run can start.

:func:`measure` runs ``pe-mujoco reproduce --out DIR`` (the README's Quick start command, paper
scale, kinematic, with the video when a GL back-end is there) twice in fresh subprocesses, each
into its own temporary --out, with NUMBA_CACHE_DIR set to one empty temporary folder shared by
both: the first run finds no compiled kernel and compiles them all (and writes them there), the
second loads them, as on the second run of a fresh install. The user's own kernel cache (the
package's ``__pycache__``) is neither read nor changed; numba puts every cache=True kernel under
NUMBA_CACHE_DIR when it is set (its user-provided cache locator comes first), and the first run
is checked to have written index files (*.nbi) there.

Matplotlib's font cache (MPLCONFIGDIR) is the user's own, so the difference between the two runs
is numba's compile time (and a cold file cache), not matplotlib's first start.
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from ...core.errors import RunFailed

TARGET_RATIO = 2.0          # the first run should take at most twice the second


def reproduce_command(out: Path, scale: str = "paper", extra: tuple[str, ...] = ()) -> list[str]:
    """The README's main command (`pe-mujoco reproduce --out DIR`) as this interpreter runs it."""
    command = [sys.executable, "-m", "pe_mujoco", "reproduce", "--out", str(out)]
    if scale != "paper":
        command += ["--scale", scale]
    return command + list(extra)


def _tail(text: str) -> str:
    lines = [line for line in (text or "").strip().splitlines() if line.strip()]
    return lines[-1] if lines else "(no output)"


def measure(scale: str = "paper", *, extra: tuple[str, ...] = (), command=None, timeout_s: float | None = 1800.0,
            log=None) -> dict:
    """Both runs' wall times (s) and their ratio; see the module doc.

    command: a callable out -> argv that replaces the reproduce command (for tests); extra: more
    arguments for it (e.g. ("--no-video",)). A run that fails raises RuntimeError with its last
    line of stderr. Returns {"first_s", "second_s", "ratio", "target_ratio", "scale", "command",
    "kernels_cached"} (kernels_cached: the *.nbi index files the first run left in the fresh cache).
    """
    from ...core.config import preset
    preset(scale)                                           # validates the scale before any work
    make = command or (lambda out: reproduce_command(out, scale, extra))
    times, shown = [], None
    with tempfile.TemporaryDirectory(prefix="pe-mujoco-first-run.") as folder:
        folder = Path(folder)
        cache = folder / "numba-cache"
        cache.mkdir()
        env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
        kernels = 0
        for run in ("first", "second"):
            argv = [str(a) for a in make(folder / f"{run}-run")]
            shown = shown or argv
            if log:
                shown_argv = ["pe-mujoco", *argv[3:]] if argv[:3] == [sys.executable, "-m", "pe_mujoco"] else argv
                log(f"{run} run ({'empty numba cache' if run == 'first' else 'kernels cached'}): {' '.join(shown_argv)}")
            start = time.perf_counter()
            try:
                result = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=timeout_s)
            except subprocess.TimeoutExpired:
                raise RunFailed(f"the {run} run took longer than {timeout_s:g} s") from None
            seconds = time.perf_counter() - start
            if result.returncode != 0:
                raise RunFailed(f"the {run} run failed (status {result.returncode}): {_tail(result.stderr)}")
            times.append(seconds)
            if run == "first":
                kernels = sum(1 for _ in cache.rglob("*.nbi"))
                if kernels == 0:      # nothing compiled into the empty cache: the ratio would not be a first run's
                    raise RunFailed(f"the first run wrote no compiled kernel into NUMBA_CACHE_DIR ({cache}): "
                                       "numba did not use it, so the two runs cannot be told apart")
    first, second = times
    return {"first_s": first, "second_s": second, "ratio": first / second, "target_ratio": TARGET_RATIO,
            "scale": scale, "command": shown, "kernels_cached": kernels}


def summary_line(figures: dict) -> str:
    """One line: first and second wall time, their ratio and the target."""
    scale = "" if figures["scale"] == "paper" else f" --scale {figures['scale']}"
    verdict = "" if figures["ratio"] <= figures["target_ratio"] else ": ABOVE the target"
    return (f"first run of `pe-mujoco reproduce{scale}`: {figures['first_s']:.1f} s (numba compile included, "
            f"{figures['kernels_cached']} kernels cached), second {figures['second_s']:.1f} s: "
            f"{figures['ratio']:.2f}x (target <= {figures['target_ratio']:g}x{verdict})")


__all__ = ["TARGET_RATIO", "measure", "reproduce_command", "summary_line"]
