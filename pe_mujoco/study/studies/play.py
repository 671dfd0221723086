"""`pe-mujoco play`: one game between two policies, in one mode or in both, with its files.

    games = play(config, "classical", "sharp-turn", start=(6, 7), modes=["kinematic"], out=Path("runs/play"))

With `out`, writes play.json (policies, start, modes, capture times, the configuration),
trajectory.npz (one (plays + 1, 2, 3) path per mode) and paths.png; `video` writes a .mp4/.gif
(side by side when both modes are played).

Every argument (horizon, start, video settings and path, `out`) is checked before the game is
played (see :mod:`pe_mujoco.study.runs.validation`); `out` is held locked while its files are
written. Games longer than PROGRESS_PLAYS periods show a progress bar unless quiet.
"""
from __future__ import annotations

import dataclasses
import errno
import os
import shutil
import signal
import sys
import tempfile
import threading
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ...control import policy_files
from ...control.rollout import play_games
from ...core import files as storage
from ...core.config import EVADER, PURSUER, RunConfig
from ...core.errors import ConfigError
from ...core.game import BatchedGame
from ...core.progress import progress_bar
from ..runs import outdir, validation

VIDEO_SUFFIXES = (".mp4", ".gif")
PROGRESS_PLAYS = 20_000
FULL_DISK_BYTES = 16 * 2**20            # a video write that breaks with less free space than this: the disk is full


def partial_video(path) -> Path:
    """The file a video is written to before it is complete (pe_mujoco.envs.render.write_video's)."""
    path = Path(path)
    return path.with_name(f".{path.stem}.partial{path.suffix.lower()}")


@contextmanager
def writing_video(path):
    """While a video is written: SIGTERM stops it as Ctrl-C does (in the main thread), and on any
    failure or signal its partial file is removed; ffmpeg's broken pipe on a full disk is the one
    line "No space left on device", any other broken pipe one line naming the video."""
    partial = partial_video(path)
    previous = None
    if threading.current_thread() is threading.main_thread():
        def stop(_signum, _frame):
            raise KeyboardInterrupt
        previous = signal.signal(signal.SIGTERM, stop)
    # the encoder (ffmpeg) writes to this process's stderr: held back, and shown only if the video is written
    sys.stderr.flush()
    held, stderr = tempfile.TemporaryFile(), os.dup(2)
    os.dup2(held.fileno(), 2)
    written = False
    try:
        yield
        written = True
    except BaseException as error:
        partial.unlink(missing_ok=True)
        text = str(error)
        broken = isinstance(error, BrokenPipeError) or "Broken pipe" in text or "No space left" in text
        if isinstance(error, OSError) and (broken or error.errno in (errno.EPIPE, errno.ENOSPC)):
            try:
                free = shutil.disk_usage(Path(path).parent if str(Path(path).parent) else ".").free
            except OSError:
                free = None
            if error.errno == errno.ENOSPC or "No space left" in text or (free is not None and free < FULL_DISK_BYTES):
                raise OSError(errno.ENOSPC, "No space left on device", str(path)) from None
            raise OSError(errno.EPIPE, "the video encoder (ffmpeg) stopped: broken pipe", str(path)) from None
        raise
    finally:
        sys.stderr.flush()
        os.dup2(stderr, 2)
        os.close(stderr)
        if written:                                 # what the encoder said, as it would have been shown
            held.seek(0)
            data = held.read()
            if data:
                os.write(2, data)
        held.close()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


class _Counted:
    """A policy that advances a progress bar each period it is asked for a steering."""

    def __init__(self, policy, bar):
        self._policy, self._bar = policy, bar

    def __call__(self, obs):
        self._bar.update(1)
        return self._policy(obs)

    def __getattr__(self, name):
        return getattr(self._policy, name)


def evaluate_pair(config: RunConfig, pursuer, evader, start):
    """One recorded game from `start` (x, y) in config.mode with config.physics, at most
    config.eval_plays periods: (capture time in s or None, poses (plays + 1, 2, 3), failure).

    failure is None, or the reason the game failed (a diverged or invalid world): a failed game
    is neither a capture nor an escape, and its capture time is None."""
    game = BatchedGame(config.game, 1, config.mode, config.physics)
    try:
        rollout = play_games(game, pursuer, evader, np.asarray(start, dtype=float)[None, :], config.eval_plays, record=True)
    finally:
        game.close()
    capture = rollout.capture_time[0]
    failure = str(rollout.failure_reason[0]) if rollout.failed[0] else None
    captured = bool(rollout.captured[0])
    return (float(capture) if captured else None), rollout.trajectory[: rollout.plays[0] + 1, 0], failure


@dataclass
class Game:
    mode: str
    capture_time_s: float | None
    path: np.ndarray                  # (plays + 1, 2, 3)
    horizon_s: float
    failure: str | None = None        # why the game failed (diverged physics), else None
    plays_limit: int = 1              # the horizon in periods (horizon_s / control period)

    @property
    def outcome(self) -> str:
        if self.failure is not None:
            return f"FAILED after {(len(self.path) - 1) * self.horizon_s / max(1, self.plays_limit):.2f} s: {self.failure} (not a result)"
        if self.capture_time_s is not None:
            return f"captured at {self.capture_time_s:.2f} s"
        return f"evader escaped (no capture within {self.horizon_s:.0f} s)"


def check_video_path(video) -> None:
    if video is not None and Path(video).suffix.lower() not in VIDEO_SUFFIXES:
        raise ConfigError(f"--video must end in .mp4 or .gif, got {str(video)!r}")
    if video is not None:
        outdir.check_file(video, "--video")


def check_play_arguments(config: RunConfig, start, out, video, video_settings):
    """Every argument of a game to play, checked before it is played: (start, video settings)."""
    validation.check_plays("--max-plays", config.eval_plays)
    validation.check_run_config(config, teams=config.game.is_team)
    start = validation.check_start(start)
    check_video_path(video)
    if video is not None:
        video_settings = validation.check_video(video_settings or {})
    if out is not None:
        outdir.check_folder(out)
    return start, video_settings


def play(config: RunConfig, pursuer_spec: str, evader_spec: str, *, start=None, modes=None, out: Path | None = None,
         video: Path | None = None, video_settings: dict | None = None, quiet: bool = True) -> dict:
    """Play the two policies (names or saved files) in each of `modes` (default [config.mode]).

    Returns {"labels", "start", "games": [Game], "written": [paths]}. A team game (game.pursuers or
    game.evaders above 1) is :func:`play_teams`'s."""
    if config.game.is_team:
        return play_teams(config, pursuer_spec, evader_spec, start=start, modes=modes, out=out, video=video,
                          video_settings=video_settings)
    start, video_settings = check_play_arguments(config, start, out, video, video_settings)
    pursuer = policy_files.load_policy(pursuer_spec, PURSUER, config.game)
    evader = policy_files.load_policy(evader_spec, EVADER, config.game)
    start = tuple(float(v) for v in (start if start is not None else config.game.eval_evader_start))
    labels = (policy_files.policy_label(pursuer_spec), policy_files.policy_label(evader_spec))
    modes = list(modes or [config.mode])
    horizon = config.eval_plays * config.game.control_period
    games = []
    for mode in modes:
        bar = progress_bar(None, desc=f"play ({mode})", quiet=quiet or config.eval_plays < PROGRESS_PLAYS,
                           total=config.eval_plays)
        try:
            capture, path, failure = evaluate_pair(dataclasses.replace(config, mode=mode), _Counted(pursuer, bar), evader, start)
        finally:
            bar.close()
        games.append(Game(mode, capture, path, horizon, failure, config.eval_plays))
    written = []
    if out is not None:
        out = Path(out)
        with outdir.door(out, "play", settings={"pursuer": pursuer_spec, "evader": evader_spec, "start": list(start),
                                                "modes": modes, "config": config.to_dict()}, resume=False):
            written.append(storage.write_json(out / "play.json", {
                "pursuer": pursuer_spec, "evader": evader_spec, "start": list(start), "modes": modes,
                "capture_time_s": {g.mode: g.capture_time_s for g in games},
                "outcome": {g.mode: "failed" if g.failure else "captured" if g.capture_time_s is not None else "escaped"
                            for g in games},
                "failure": {g.mode: g.failure for g in games if g.failure}, "config": config.to_dict()}))
            written.append(storage.write_npz(out / "trajectory.npz", **{g.mode: g.path for g in games}))
            written.append(draw_paths(out / "paths.png", games, labels))
    if video is not None:
        from ...envs import render
        with writing_video(video):
            path, frames = render.write_chase_video(video, [(g.path, g.capture_time_s, g.mode) for g in games],
                                                    labels=labels, game=config.game, physics=config.physics,
                                                    **(video_settings or {}))
        written.append(Path(path))
        return {"labels": labels, "start": start, "games": games, "written": written, "video_frames": frames}
    return {"labels": labels, "start": start, "games": games, "written": written}


@dataclass
class TeamGameResult:
    """One recorded team game: each evader's capture time and captor, every robot's path."""
    mode: str
    capture_times_s: list          # (m,) s, None: free at the end
    captured_by: list              # (m,) the pursuer's index, None: free
    team_time_s: float | None      # the last capture (game.end = all) or the first (first); None: none
    path: np.ndarray               # (plays + 1, n + m, 3)
    horizon_s: float
    pursuers: int
    failure: str | None = None

    @property
    def outcome(self) -> str:
        if self.failure is not None:
            return f"FAILED after {(len(self.path) - 1) * self.horizon_s / max(1, self.plays_limit):.2f} s: {self.failure} (not a result)"
        caught = [f"evader_{j} by pursuer_{by} at {t:.2f} s" for j, (t, by) in enumerate(zip(self.capture_times_s,
                                                                                          self.captured_by)) if t is not None]
        free = [f"evader_{j}" for j, t in enumerate(self.capture_times_s) if t is None]
        parts = ["captured " + ", ".join(caught)] if caught else []
        if free:
            parts.append(f"{', '.join(free)} escaped (no capture within {self.horizon_s:.0f} s)")
        if self.team_time_s is not None:
            parts.append(f"team time {self.team_time_s:.2f} s")
        return "; ".join(parts)

    plays_limit: int = 1


def evaluate_team(config: RunConfig, players, starts=None) -> TeamGameResult:
    """One recorded team game of `players` (:class:`~pe_mujoco.control.teams.TeamPlayers`) in
    config.mode from `starts` ((R, 3); default the configuration's evaluation start), at most
    config.eval_plays periods. A failed game (a diverged world) has no capture times."""
    from ...control.teams import play_team_games
    from ...core.team_game import TeamGame
    game = TeamGame(config.game, 1, config.mode, config.physics)
    try:
        played = play_team_games(game, players, starts, config.eval_plays, record=True)
    finally:
        game.close()
    failure = str(game.failure_reason[0]) if played.failed[0] else None
    times = [None if failure or not np.isfinite(t) else float(t) for t in played.capture_time[0]]
    team_time = None if failure or not np.isfinite(played.team_time[0]) else float(played.team_time[0])
    return TeamGameResult(config.mode, times, [None if t is None else int(b) for t, b in zip(times, played.captured_by[0])],
                          team_time, played.trajectories[: played.plays[0] + 1, 0],
                          config.eval_plays * config.game.control_period, config.game.pursuers, failure, config.eval_plays)


def play_teams(config: RunConfig, pursuer_spec: str, evader_spec: str, *, start=None, modes=None,
               out: Path | None = None, video: Path | None = None, video_settings: dict | None = None) -> dict:
    """A team game (game.pursuers against game.evaders) between two policies, each shared by its
    team (every robot steers toward its assigned opponent), in each of `modes`. `start` (x, y):
    the evaders' formation centre (default game.eval_evader_start). With `out`: play.json (each
    evader's capture time and captor per mode, the configuration), trajectory.npz ((plays + 1,
    n + m, 3) per mode) and paths.png; `video`: every car, side by side when both modes are played."""
    from ...control.teams import TeamPlayers
    start, video_settings = check_play_arguments(config, start, out, video, video_settings)
    game_config = config.game
    if start is not None:
        game_config = dataclasses.replace(game_config, eval_evader_start=tuple(start))
        config = dataclasses.replace(config, game=game_config)
    pursuer = policy_files.load_policy(pursuer_spec, PURSUER, game_config)
    evader = policy_files.load_policy(evader_spec, EVADER, game_config)
    players = TeamPlayers(game_config, pursuer, evader)
    labels = (policy_files.policy_label(pursuer_spec), policy_files.policy_label(evader_spec))
    modes = list(modes or [config.mode])
    games = [evaluate_team(dataclasses.replace(config, mode=mode), players) for mode in modes]
    starts = [list(pose) for pose in game_config.start_poses()]
    written = []
    if out is not None:
        out = Path(out)
        with outdir.door(out, "play", settings={"pursuer": pursuer_spec, "evader": evader_spec, "starts": starts,
                                                "modes": modes, "config": config.to_dict()}, resume=False):
            written.append(storage.write_json(out / "play.json", {
                "pursuer": pursuer_spec, "evader": evader_spec, "pursuers": game_config.pursuers,
                "evaders": game_config.evaders, "starts": starts, "modes": modes,
                "capture_time_s": {g.mode: g.capture_times_s for g in games},
                "captured_by": {g.mode: g.captured_by for g in games},
                "team_time_s": {g.mode: g.team_time_s for g in games},
                "outcome": {g.mode: "failed" if g.failure else "captured" if g.team_time_s is not None else "escaped"
                            for g in games},
                "failure": {g.mode: g.failure for g in games if g.failure}, "config": config.to_dict()}))
            written.append(storage.write_npz(out / "trajectory.npz", **{g.mode: g.path for g in games}))
            written.append(draw_team_paths(out / "paths.png", games, labels))
    result = {"labels": labels, "start": tuple(game_config.eval_evader_start), "games": games, "written": written}
    if video is not None:
        from ...envs import render
        with writing_video(video):
            path, frames = render.write_chase_video(
                video, [(g.path, [np.nan if t is None else t for t in g.capture_times_s], g.mode) for g in games],
                labels=labels, game=game_config, physics=config.physics, **(video_settings or {}))
        written.append(Path(path))
        result["video_frames"] = frames
    return result


def draw_team_paths(path: Path, games: list[TeamGameResult], labels) -> Path:
    """Every robot's path of each game (kinematic dashed when both modes are drawn), each capture marked."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..reports.figures import save
    fig, ax = plt.subplots(figsize=(6, 5))
    for game in games:
        style = "--" if game.mode == "kinematic" and len(games) > 1 else "-"
        n = game.pursuers
        for r in range(game.path.shape[1]):
            name = f"pursuer_{r}" if r < n else f"evader_{r - n}"
            color = plt.cm.Reds(0.9 - 0.4 * r / max(n, 1)) if r < n else plt.cm.Blues(0.9 - 0.4 * (r - n) / max(game.path.shape[1] - n, 1))
            ax.plot(game.path[:, r, 0], game.path[:, r, 1], style, color=color, label=f"{name} ({game.mode})")
        for j, t in enumerate(game.capture_times_s):
            if t is not None:
                ax.plot(*game.path[-1, n + j, :2], "k*", ms=8)
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6)
    ax.set_title(f"{labels[0]} vs {labels[1]}: " + "; ".join(f"{g.mode}: {g.outcome}" for g in games), fontsize=7,
                 wrap=True)
    save(fig, Path(path))
    return Path(path)


def draw_paths(path: Path, games: list[Game], labels) -> Path:
    """Both robots' paths of each game (kinematic dashed when both modes are drawn)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from ..reports.figures import save
    fig, ax = plt.subplots(figsize=(6, 5))
    for game in games:
        style = "--" if game.mode == "kinematic" and len(games) > 1 else "-"
        ax.plot(game.path[:, 0, 0], game.path[:, 0, 1], "r" + style, label=f"pursuer ({game.mode})")
        ax.plot(game.path[:, 1, 0], game.path[:, 1, 1], "b" + style, label=f"evader ({game.mode})")
        ax.plot(*game.path[-1, :, :2].T, "ko", ms=4)
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{labels[0]} vs {labels[1]}: " + "; ".join(f"{g.mode}: {g.outcome}" for g in games), fontsize=8)
    save(fig, Path(path))
    return Path(path)


__all__ = ["Game", "TeamGameResult", "check_video_path", "draw_paths", "draw_team_paths", "evaluate_pair", "evaluate_team",
           "partial_video", "play", "play_teams", "writing_video"]
