"""Off-screen frames and videos of chases, in both modes through the same MuJoCo scene.

    from pe_mujoco.envs.render import ChaseRenderer
    with ChaseRenderer(width=640, height=480, quality="fast") as renderer:
        frames = renderer.trajectory_frames(trajectory)        # trajectory: (T + 1, 2, 3) poses
        frame = renderer.env_frame(env)                          # a dm_control chase environment

The scene is the simulation's own: ChaseRenderer(game=..., physics=...) compiles it by the one
compile path, :func:`pe_mujoco.core.scene.compile_model(physics, game) <pe_mujoco.core.scene.compile_model>`,
so each car is drawn with its game's wheelbase; or pass a compiled model
(``model=env.physics.model.ptr``), which the renderer copies (its visual settings change only
in the copy). :meth:`ChaseRenderer.for_env` does that for a dm_control chase environment.

Cameras: "follow" (a top view that keeps both cars in frame, zooming out as they separate),
"chase" (behind the pursuer), or any camera of the model by name ("top", "evader/chase").
Each car's path so far is drawn as a trail on the floor, the capture radius as a ring around
the evader, and a text overlay gives time, distance, mode and the policies; capture is marked.
Choose the GL back-end with :func:`pe_mujoco.envs.gl.configure` before anything imports mujoco.
"""
from __future__ import annotations

import copy
import dataclasses
import math
from pathlib import Path

import numpy as np

from ..core.config import ROLES, GameConfig, PhysicsConfig

QUALITIES = ("fast", "default", "high")
TRAIL_SEGMENTS = 300
TRAIL_COLORS = ((0.95, 0.25, 0.2, 0.9), (0.25, 0.5, 1.0, 0.9))
FIELD_OF_VIEW = 45.0


def _mujoco():
    from ..core import scene as car_model
    return car_model


def car_names(model) -> list[str]:
    """The cars of a compiled chase scene, [pursuers..., evaders...]: "pursuer" and "evader" in 1v1,
    pursuer_0 ... and evader_0 ... in a team game."""
    names = {model.body(i).name.split("/")[0] for i in range(model.nbody) if model.body(i).name.endswith("/chassis")}
    if names == set(ROLES):
        return list(ROLES)
    return sorted(names, key=lambda name: (not name.startswith("pursuer"), int(name.rsplit("_", 1)[1])))


def trail_color(role: int, member: int = 0, members: int = 1) -> tuple:
    """A car's trail: its role's colour, lighter for each later member of a team."""
    red, green, blue, alpha = TRAIL_COLORS[role]
    light = 0.4 * member / max(members - 1, 1) if members > 1 else 0.0
    return (red + (1 - red) * light, green + (1 - green) * light, blue + (1 - blue) * light, alpha)


def follow_camera_target(points: np.ndarray, aspect: float, margin: float = 2.5) -> tuple[np.ndarray, float]:
    """Look-at point and distance of a straight-down camera that keeps `points` (N, 2) in view."""
    low, high = points.min(axis=0), points.max(axis=0)
    center = 0.5 * (low + high)
    half = 0.5 * (high - low) + margin
    half_height = max(half[1], half[0] / aspect)
    return center, max(6.0, half_height / math.tan(math.radians(FIELD_OF_VIEW / 2)))


def steering_from_headings(headings: np.ndarray, speeds, wheelbases, period: float) -> np.ndarray:
    """Steering (T + 1, 2) that turned each robot by its heading change over the next period,
    u = atan(R dtheta / (V T)), from headings (T + 1, 2); the last sample repeats the one before."""
    turn = np.diff(np.unwrap(headings, axis=0), axis=0)
    turn = np.concatenate([turn, turn[-1:]]) if len(turn) else np.zeros_like(headings)
    return np.arctan(np.asarray(wheelbases) * turn / (np.asarray(speeds) * period))


class ChaseRenderer:
    """Renders the chase scene off-screen; frames are (height, width, 3) uint8 arrays.

    game: the game drawn (wheelbases, speeds, capture radius, period; default the paper's);
    physics: a PhysicsConfig or a dict of its fields (default the paper's). The scene is
    compile_model(physics, game), the simulation's compile path. model: a compiled scene instead
    (an MjModel, or dm_control's wrapper, e.g. env.physics.model); it is copied, and without
    `game` the game takes the model's wheelbases; with `game` the two must agree.
    """

    def __init__(self, *, width: int = 640, height: int = 480, quality: str = "fast", camera: str = "follow",
                 game: GameConfig | None = None, physics: PhysicsConfig | dict | None = None, model=None):
        if quality not in QUALITIES:
            raise ValueError(f"quality must be one of {list(QUALITIES)}, got {quality!r}")
        if not (isinstance(width, int) and isinstance(height, int) and 16 <= width <= 7680 and 16 <= height <= 4320):
            raise ValueError(f"width and height must be integers in [16, 7680] x [16, 4320], got {width}x{height}")
        car_model = _mujoco()
        mujoco = car_model.mujoco
        self.mujoco, self.car_model = mujoco, car_model
        if model is None:
            self.game = game or GameConfig()
            compile_scene = car_model.compile_team_model if self.game.is_team else car_model.compile_model
            self.model = compile_scene(PhysicsConfig.coerce(physics), self.game)
        else:
            if physics is not None:
                raise ValueError("give ChaseRenderer either physics (it compiles the scene) or a compiled model, not both")
            model = getattr(model, "ptr", model)              # dm_control's wrapper -> mujoco.MjModel
            if not isinstance(model, mujoco.MjModel):
                raise TypeError(f"model must be a mujoco.MjModel (or dm_control's wrapper of one), got {type(model).__name__}")
            self.model = copy.copy(model)                      # the caller's model keeps its visual settings
            names = car_names(self.model)
            roles = [ROLES[0] if name.startswith(ROLES[0]) else ROLES[1] for name in names]
            wheelbases = [car_model.CarIndex(self.model, name).wheelbase for name in names]
            if game is None:
                pursuers = roles.count(ROLES[0])
                game = dataclasses.replace(GameConfig(pursuers=pursuers, evaders=len(names) - pursuers),
                                           pursuer_wheelbase=wheelbases[0], evader_wheelbase=wheelbases[-1])
            if game.robots != len(names):
                raise ValueError(f"the model has {len(names)} cars but the game {game.robots}: compile the model "
                                 "from this game")
            wanted_wheelbases = game.robot_values("wheelbase") if game.is_team else game.wheelbases
            for name, role, drawn, wanted in zip(names, roles, wheelbases, wanted_wheelbases):
                if abs(drawn - wanted) > 1e-6:
                    raise ValueError(f"the model's {name} has a {drawn:g} m wheelbase but game.{role}_wheelbase is "
                                     f"{wanted:g} m: compile the model from this game (scene.compile_model(physics, game))")
            self.game = game
        self.model.vis.global_.offwidth = max(self.model.vis.global_.offwidth, width)
        self.model.vis.global_.offheight = max(self.model.vis.global_.offheight, height)
        self.model.vis.quality.offsamples = {"fast": 0, "default": 4, "high": 8}[quality]
        if quality == "high":
            self.model.vis.quality.shadowsize = 4096
        self.quality, self.width, self.height = quality, width, height
        self.data = mujoco.MjData(self.model)
        self.names = car_names(self.model)
        self.pursuers = sum(name.startswith(ROLES[0]) for name in self.names)
        self.cars = [car_model.CarIndex(self.model, name) for name in self.names]
        evaders = len(self.names) - self.pursuers
        self._trail_colors = (TRAIL_COLORS if len(self.names) == 2 else
                              [trail_color(0, k, self.pursuers) for k in range(self.pursuers)]
                              + [trail_color(1, k, evaders) for k in range(evaders)])
        self._speeds = list(self.game.robot_values("speed")) if self.game.is_team else list(self.game.speeds)
        self._wheelbases = [car.wheelbase for car in self.cars]              # as the scene has them
        self._renderer = mujoco.Renderer(self.model, height, width)
        self._camera = mujoco.MjvCamera()
        self.camera = camera
        names = {self.model.camera(i).name for i in range(self.model.ncam)}
        if camera == "chase":
            self._camera_id = self.model.camera(f"{self.names[0]}/chase").id
        elif camera == "follow":
            self._camera_id = None
        elif camera in names:
            self._camera_id = self.model.camera(camera).id
        else:
            raise ValueError(f"camera must be 'follow', 'chase' or one of {sorted(names)}, got {camera!r}")
        # A camera riding on a car looks along the floor to the horizon, far outside the sun's shadow map,
        # where the map's edge draws black streaks across the distant floor: such views render without
        # shadows (reflections and anti-aliasing kept). Views from above keep their shadows.
        self._shadows = quality != "fast" and not (self._camera_id is not None
                                                   and self.model.camera(self._camera_id).bodyid != 0)
        self._distance = None

    @classmethod
    def for_env(cls, env, **options) -> ChaseRenderer:
        """A renderer of a dm_control chase environment's own scene (its model and game)."""
        return cls(game=env.task.game_config, model=env.physics.model, **options)

    # -- context -------------------------------------------------------------------------------
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # -- frames ----------------------------------------------------------------------------------
    def _update_camera(self, fit_points: np.ndarray):
        mujoco = self.mujoco
        if self._camera_id is not None:
            return self._camera_id
        center, distance = follow_camera_target(fit_points, self.width / self.height)
        self._distance = distance if self._distance is None else self._distance + 0.15 * (distance - self._distance)
        cam = self._camera
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = [center[0], center[1], 0.0]
        cam.distance, cam.elevation, cam.azimuth = self._distance, -90.0, 90.0
        return cam

    def _decorate(self, trails, capture_points, rings) -> None:
        mujoco = self.mujoco
        scene = self._renderer.scene

        def add(kind, size, pos, rgba, mat=None):
            if scene.ngeom >= scene.maxgeom:
                return None
            geom = scene.geoms[scene.ngeom]
            mujoco.mjv_initGeom(geom, kind, np.asarray(size, float), np.asarray(pos, float),
                                np.asarray(np.eye(3) if mat is None else mat, float).ravel(), np.asarray(rgba, np.float32))
            scene.ngeom += 1
            return geom

        # trails: lines in the fast look (cheap to rasterise), thin capsules otherwise
        kind = mujoco.mjtGeom.mjGEOM_LINE if self.quality == "fast" else mujoco.mjtGeom.mjGEOM_CAPSULE
        width = 3.0 if self.quality == "fast" else 0.04
        for trail, rgba in zip(trails, self._trail_colors):
            if len(trail) < 2:
                continue
            step = max(1, int(math.ceil((len(trail) - 1) / TRAIL_SEGMENTS)))
            points = np.concatenate([trail[::step], trail[-1:]])
            moved = np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-9
            for a, b in zip(points[:-1][moved], points[1:][moved]):
                geom = add(kind, [width, width, width], [0, 0, 0], rgba)
                if geom is not None:
                    mujoco.mjv_connector(geom, kind, width, np.array([a[0], a[1], 0.02]), np.array([b[0], b[1], 0.02]))
        for name in rings:                    # the capture radius around each evader in the game
            evader = self.data.site(f"{name}/reference").xpos
            add(mujoco.mjtGeom.mjGEOM_CYLINDER, [self.game.capture_radius, self.game.capture_radius, 0.01],
                [evader[0], evader[1], 0.03], (1.0, 0.85, 0.1, 0.8))
        for point in capture_points:          # each capture marked
            add(mujoco.mjtGeom.mjGEOM_CYLINDER, [0.6, 0.6, 0.005], [point[0], point[1], 0.025], (1.0, 0.85, 0.1, 0.5))

    def _overlay(self, frame: np.ndarray, lines: list[str]) -> np.ndarray:
        if not lines:
            return frame
        from PIL import Image, ImageDraw, ImageFont
        image = Image.fromarray(frame)
        draw = ImageDraw.Draw(image)
        size = max(12, self.height // 32)
        font = ImageFont.load_default(size=size)
        y = 6
        for line in lines:
            draw.text((9, y + 1), line, fill=(0, 0, 0), font=font)
            draw.text((8, y), line, fill=(255, 255, 255), font=font)
            y += size + 4
        return np.asarray(image)

    def scene_frame(self, *, trails=(), capture_point=None, text=(), fit_points=None, capture_points=None,
                    rings=None) -> np.ndarray:
        """Render the current self.data. capture_point (or capture_points, a list): captures to mark;
        rings: the cars (names) with a capture-radius ring, by default every evader."""
        mujoco = self.mujoco
        positions = np.array([self.data.site(f"{name}/reference").xpos[:2] for name in self.names])
        fit = positions if fit_points is None else np.concatenate([positions, fit_points])
        camera = self._update_camera(fit)
        self._renderer.update_scene(self.data, camera)
        fast = self.quality == "fast"
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = self._shadows
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = not fast
        marks = list(capture_points) if capture_points is not None else ([] if capture_point is None else [capture_point])
        self._decorate(trails, marks, self.names[self.pursuers:] if rings is None else rings)
        return self._overlay(self._renderer.render().copy(), list(text))

    def set_poses(self, poses: np.ndarray, steering=None) -> None:
        """Place every car (poses (R, 3)) with its front wheels at `steering` (R,) (default straight)."""
        steering = np.zeros(len(self.cars)) if steering is None else steering
        for car, pose, speed, steer in zip(self.cars, poses, self._speeds, steering):
            car.write_pose(self.data.qpos, self.data.qvel, pose[0], pose[1], pose[2], speed, steer)
        self._place()

    def _place(self) -> None:
        self.mujoco.mj_kinematics(self.model, self.data)
        self.mujoco.mj_camlight(self.model, self.data)          # body-attached cameras follow

    def trajectory_frames(self, trajectory: np.ndarray, *, fps: float | None = None, capture_time=None,
                          labels: tuple[str, str] = ("", ""), mode: str = "", fit_trajectories=()):
        """Yield frames of a recorded game, trajectory (T + 1, R, 3) sampled every period T.

        capture_time: the capture time in s (None: an escape), or for a team game one per evader
        (NaN or None: free); each capture is marked where it happened, and a captured evader loses
        its ring. fps defaults to 1 / T (one frame per period: real time); other rates interpolate
        the poses. fit_trajectories: other games the follow camera keeps in frame too (side by side).
        """
        period = self.game.control_period
        fps = 1.0 / period if fps is None else fps
        if fps <= 0:
            raise ValueError(f"fps must be > 0, got {fps}")
        trajectory = np.asarray(trajectory, dtype=float)
        robots, n = trajectory.shape[1], self.pursuers
        if robots != len(self.cars):
            raise ValueError(f"trajectory must have shape (T + 1, {len(self.cars)}, 3) for this scene, got {trajectory.shape}")
        team = robots != 2
        times_caught = [capture_time] if not team else list(capture_time if capture_time is not None else [None] * (robots - n))
        times_caught = [math.inf if c is None or not np.isfinite(c) else float(c) for c in times_caught]
        steering = steering_from_headings(trajectory[:, :, 2], self._speeds, self._wheelbases, period)
        duration = (len(trajectory) - 1) * period
        times = np.arange(0.0, duration + 1e-9, 1.0 / fps)
        sample = np.arange(len(trajectory)) * period
        unwrapped = trajectory.copy()
        unwrapped[:, :, 2] = np.unwrap(trajectory[:, :, 2], axis=0)
        others = [np.asarray(t, float) for t in fit_trajectories]
        self._distance = None
        for t in times:
            poses = np.array([[np.interp(t, sample, unwrapped[:, r, k]) for k in range(3)] for r in range(robots)])
            index = min(int(t / period + 1e-9), len(trajectory) - 1)
            self.set_poses(poses, steering[index])
            trails = [np.concatenate([trajectory[: index + 1, r, :2], poses[None, r, :2]]) for r in range(robots)]
            caught = [t >= c - 1e-9 for c in times_caught]
            fit = np.concatenate([o[min(index, len(o) - 1), :, :2] for o in others]) if others else None
            free = [j for j in range(robots - n) if not caught[j]] or list(range(robots - n))
            distance = min(float(np.hypot(*(poses[n + j, :2] - poses[i, :2]))) for i in range(n) for j in free)
            if team:
                text = [f"t = {t:5.1f} s   nearest {distance:5.2f} m   captured {sum(caught)}/{robots - n}   {mode}",
                        f"pursuers: {labels[0]}   evaders: {labels[1]}"]
                text += [f"evader_{j} CAPTURED at {times_caught[j]:.2f} s" for j in range(robots - n) if caught[j]]
                rings = [self.names[n + j] for j in range(robots - n) if not caught[j]]
            else:
                text = [f"t = {t:5.1f} s   distance {distance:5.2f} m   {mode}", f"pursuer: {labels[0]}   evader: {labels[1]}"]
                if caught[0]:
                    text.append(f"CAPTURED at {times_caught[0]:.2f} s")
                rings = None
            marks = [poses[n + j, :2] for j in range(robots - n) if caught[j]]
            yield self.scene_frame(trails=trails, capture_points=marks, text=text, fit_points=fit, rings=rings)

    def env_frame(self, env, *, text=()) -> np.ndarray:
        """A frame of a dm_control chase environment's current scene (the renderer should be made
        from the same game, e.g. by :meth:`for_env`)."""
        if env.physics.data.qpos.shape != self.data.qpos.shape:
            raise ValueError("this environment's scene is not the renderer's: make the renderer with "
                             "ChaseRenderer.for_env(env)")
        self.data.qpos[:] = env.physics.data.qpos
        self.data.qvel[:] = env.physics.data.qvel
        self._place()
        return self.scene_frame(text=text)


def side_by_side(frames, gap: int = 4) -> np.ndarray:
    """Frames of the same size in one row, left to right, with thin dark gaps."""
    spacer = np.zeros((frames[0].shape[0], gap, 3), dtype=np.uint8)
    parts = [frames[0]]
    for frame in frames[1:]:
        parts += [spacer, frame]
    return np.concatenate(parts, axis=1)


def frame_grid(frames, columns: int = 4, gap: int = 4) -> np.ndarray:
    """Frames (each (H, W, 3), the same size) in rows of up to `columns`, side by side (see
    :func:`side_by_side`), the rows `gap` pixels apart; the last row padded with black frames.
    One frame is returned as it is."""
    frames = list(frames)
    if len(frames) == 1:
        return frames[0]
    columns = min(columns, len(frames))
    frames += [np.zeros_like(frames[0])] * (-len(frames) % columns)
    rows = [side_by_side(frames[k:k + columns], gap=gap) for k in range(0, len(frames), columns)]
    parts = [rows[0]]
    for row in rows[1:]:
        parts += [np.zeros((gap, row.shape[1], 3), dtype=np.uint8), row]
    return np.concatenate(parts, axis=0)


def write_video(path, frames, fps: float) -> tuple[Path, int]:
    """Write frames to .mp4 (ffmpeg, H.264) or .gif; returns the path and the frame count."""
    import imageio.v2 as imageio
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".mp4", ".gif"):
        raise ValueError(f"video must end in .mp4 or .gif, got {path.name!r}")
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.stem}.partial{suffix}")
    count = 0
    if suffix == ".mp4":
        writer = imageio.get_writer(temporary, format="FFMPEG", fps=fps, codec="libx264", quality=7,
                                    macro_block_size=2, pixelformat="yuv420p")
    else:
        writer = imageio.get_writer(temporary, format="GIF", duration=1000.0 / fps, loop=0)
    try:
        for frame in frames:
            writer.append_data(frame)
            count += 1
    finally:
        writer.close()
    temporary.replace(path)
    return path, count


def write_chase_video(path, games, *, labels=("", ""), game: GameConfig | None = None,
                      physics: PhysicsConfig | dict | None = None, model=None, camera: str = "follow",
                      quality: str = "fast", fps: float | None = None, width: int = 640, height: int = 480,
                      max_seconds: float | None = None) -> tuple[Path, int]:
    """A video of one recorded game, or of several side by side with one shared camera.

    games: a list of (trajectory (T + 1, 2, 3), capture_time or None, mode label). Videos play
    at real time by default (fps = 1 / T); max_seconds cuts long games (escapes). game, physics
    and model: the scene, as :class:`ChaseRenderer` takes them (the run's config.game and
    config.physics draw the cars the run simulated).
    """
    renderers = []
    try:
        for _ in games:
            renderers.append(ChaseRenderer(width=width, height=height, quality=quality, camera=camera, game=game,
                                           physics=physics, model=model))
        game = renderers[0].game if renderers else (game or GameConfig())     # with a model alone: the model's
        fps = 1.0 / game.control_period if fps is None else fps
        if max_seconds is not None:
            keep = int(round(max_seconds / game.control_period)) + 1
            def within(capture):      # a capture after the cut is not shown (one time, or one per evader)
                if capture is None or np.isscalar(capture):
                    return capture if capture is None or capture <= max_seconds else None
                return [c if c is not None and c <= max_seconds else np.nan for c in capture]
            games = [(t[:keep], within(c), m) for t, c, m in games]
        everything = [t for t, _, _ in games]
        streams = [r.trajectory_frames(t, fps=fps, capture_time=c, labels=labels, mode=m,
                                       fit_trajectories=[o for o in everything if o is not t])
                   for r, (t, c, m) in zip(renderers, games)]

        def frames():
            last = [None] * len(streams)
            while True:
                fresh = [next(s, None) for s in streams]
                if all(f is None for f in fresh):
                    return
                last = [new if new is not None else old for new, old in zip(fresh, last)]
                yield last[0] if len(last) == 1 else side_by_side(last)
        return write_video(path, frames(), fps)
    finally:
        for renderer in renderers:
            renderer.close()

