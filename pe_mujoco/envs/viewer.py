"""MuJoCo's interactive viewer on the live chase (``mujoco.viewer.launch_passive``).

The viewer shows the scene kept in the task's `Physics` after every step, paced to real time
(one control period per step), with MuJoCo's own pausing (space) and camera controls (mouse;
Esc frees the camera). It needs a display: with none, opening it fails with one line naming
DISPLAY. `run_viewer` plays one game between two policies in it, as ``pe-mujoco play --viewer``.
"""
from __future__ import annotations

import os
import socket
import sys
import threading
import time
import warnings

import numpy as np

from ..core.errors import Unavailable
from .render import follow_camera_target


class ViewerUnavailable(Unavailable):
    """MuJoCo's viewer cannot open here (no display)."""


_INSTEAD = "run it on a desktop, under xvfb-run, or use render_mode='rgb_array' / --video instead"


def x_server_answers(display: str, timeout: float = 1.0) -> bool:
    """Whether an X server listens at `display` ("[host]:N[.screen]"): the local socket
    /tmp/.X11-unix/XN (Linux's abstract one too) for ":N" and "unix:N", TCP port 6000 + N on
    the host otherwise (an ssh-forwarded "localhost:10.0"). True when `display` cannot be parsed."""
    host, _, rest = display.rpartition(":")
    number = rest.split(".")[0]
    if not number.isdigit():
        return True
    sockets = []
    if host in ("", "unix"):
        if os.path.exists(f"/tmp/.X11-unix/X{number}"):
            return True
        if sys.platform.startswith("linux"):
            sockets.append((socket.AF_UNIX, f"\0/tmp/.X11-unix/X{number}"))
    else:
        sockets.append((socket.AF_INET, (host, 6000 + int(number))))
    for family, address in sockets:
        try:
            with socket.socket(family, socket.SOCK_STREAM) as probe:
                probe.settimeout(timeout)
                probe.connect(address)
                return True
        except OSError:
            continue
    return False


def check_display() -> None:
    """Raise ViewerUnavailable (one line) unless an X or Wayland display is set (Linux) and,
    for X, a server answers there (a stale DISPLAY would print GLFW's three lines instead)."""
    if not sys.platform.startswith("linux") or os.environ.get("WAYLAND_DISPLAY"):
        return
    display = os.environ.get("DISPLAY")
    if not display:
        raise ViewerUnavailable(f"MuJoCo's viewer needs a display, and DISPLAY is not set: {_INSTEAD}")
    if not x_server_answers(display):
        raise ViewerUnavailable(f"MuJoCo's viewer cannot open DISPLAY={display}: no X server answers there "
                                f"(a stale DISPLAY?): {_INSTEAD}")


_ACTIVE: list = []        # the one open LiveViewer: GLFW cannot run two viewers' render loops at once


class LiveViewer:
    """A passive MuJoCo viewer on a dm_control Physics; `sync()` shows its current state.

    One is open per process at a time: opening another closes the earlier one (with a warning),
    whose `sync()` then does nothing."""

    def __init__(self, physics, *, period: float, realtime: bool = True, show_ui: bool = False):
        check_display()
        import mujoco
        import mujoco.viewer
        for earlier in list(_ACTIVE):          # close() removes it from the list
            if earlier.is_running():
                warnings.warn("MuJoCo's viewer shows one game at a time: the earlier environment's viewer was closed",
                              RuntimeWarning, stacklevel=3)
            earlier.close()
        self.physics, self.period, self.realtime = physics, float(period), realtime
        self._mujoco = mujoco
        before = set(threading.enumerate())
        self._handle = mujoco.viewer.launch_passive(physics.model.ptr, physics.data.ptr,
                                                    show_left_ui=show_ui, show_right_ui=show_ui)
        self._threads = [t for t in set(threading.enumerate()) - before if "_launch_internal" in t.name]
        self._last = None
        self.following = True                      # the camera follows both cars until the user moves it
        _ACTIVE.append(self)
        self._place_camera()

    _placed = None            # (lookat x, y, distance) the camera was last given by _place_camera
    _names = None             # the cars the camera frames (every car of the scene)
    _syncs = 0

    def _place_camera(self) -> None:
        """A top view over both cars, followed as they drive (the video's ``--camera follow``: the
        centre of the two, the distance that frames them, eased); once the user moves the camera
        with the mouse it stays theirs (Esc gives a free camera)."""
        physics = self.physics
        if self._names is None:
            from .render import car_names
            self._names = car_names(physics.model)
        points = np.array([physics.car_pose(name)[:2] for name in self._names])
        center, distance = follow_camera_target(points, 4 / 3)
        with self._handle.lock():
            cam = self._handle.cam
            placed = self._placed
            if placed is not None and self._syncs > 1 and (
                    cam.type != self._mujoco.mjtCamera.mjCAMERA_FREE
                    or not np.allclose([cam.lookat[0], cam.lookat[1], cam.distance], placed, atol=1e-6)):
                self.following = False                 # the user took the camera
                return
            if placed is not None and self._syncs > 1:
                distance = placed[2] + 0.15 * (distance - placed[2])
            cam.type = self._mujoco.mjtCamera.mjCAMERA_FREE
            cam.lookat[:] = [center[0], center[1], 0.0]
            cam.distance, cam.elevation, cam.azimuth = distance, -90.0, 90.0
            self._placed = (float(cam.lookat[0]), float(cam.lookat[1]), float(cam.distance))

    def is_running(self) -> bool:
        return self._handle is not None and self._handle.is_running()

    def sync(self) -> None:
        """Show the physics' current state; waits so that each call lasts one control period."""
        if not self.is_running():
            return
        if self.realtime and self._last is not None:
            delay = self._last + self.period - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
        if self.following:
            self._place_camera()
        self._handle.sync()
        self._syncs += 1
        self._last = time.perf_counter()

    def close(self) -> None:
        if self._handle is None:
            return
        handle, self._handle = self._handle, None
        if self in _ACTIVE:
            _ACTIVE.remove(self)
        handle.close()
        # wait for the viewer's thread to let go of its window and GL context before another opens
        for thread in self._threads:
            thread.join(timeout=10.0)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def run_viewer(pursuer, evader, *, mode: str = "kinematic", evader_start=(6.0, 7.0, 0.0), max_plays: int | None = None,
               game=None, realtime: bool = True, on_step=None, **task_options) -> dict:
    """Play one game of two policies (pe_mujoco policy objects) live in MuJoCo's viewer.

    Ends at capture, after `max_plays` control periods (default: the task's time limit), or when
    the viewer window is closed. Returns {"captured": bool, "time": simulated seconds, "plays": n,
    "closed": bool (the window was closed first), "failed": bool (a diverged world: neither capture
    nor escape), "failure_reason": str ("" unless failed)}."""
    check_display()
    from .chase import load
    if game is not None:
        import dataclasses
        task_options = {**{k: v for k, v in dataclasses.asdict(game).items() if k != "control_period"},
                        "control_timestep": game.control_period, **task_options}
    if max_plays is not None:
        if not isinstance(max_plays, int) or max_plays < 1:
            raise ValueError(f"max_plays must be an integer >= 1, got {max_plays!r}")
        period = task_options.get("control_timestep", 0.1)
        task_options.setdefault("time_limit", max_plays * period + 1e-9)
    team = game is not None and game.is_team
    if team:                  # the game's own starts (its formation and evaluation start); one policy per role
        from ..control.teams import TeamPlayers
        from .team_chase import load_team
        players = TeamPlayers(game, pursuer, evader)
        env = load_team(mode, **task_options)
    else:
        env = load(mode=mode, evader_start=evader_start, **task_options)
    try:
        step = env.reset()
        plays, closed = 0, False
        with LiveViewer(env.physics, period=env.control_timestep(), realtime=realtime) as viewer:
            viewer.sync()
            while not step.last():
                if not viewer.is_running():
                    closed = True
                    break
                observation = env.task.game.observation()
                if team:
                    steering = [np.array([u]) for u in players(observation)[0]]
                else:
                    steering = [np.asarray(pursuer(observation), float).reshape(1),
                                np.asarray(evader(observation), float).reshape(1)]
                step = env.step(steering)
                plays += 1
                viewer.sync()
                if on_step is not None:
                    on_step(viewer, plays)
                if max_plays is not None and plays >= max_plays:
                    break
        failed = bool(env.task.failed)                     # a diverged world: neither capture nor escape
        captured = bool(step.last() and step.discount == 0.0 and not failed)
        return {"captured": captured, "time": float(env.physics.data.time), "plays": plays, "closed": closed,
                "failed": failed, "failure_reason": str(env.task.game.failure_reason[0]) if failed else ""}
    finally:
        env.close()
