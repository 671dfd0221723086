"""The `pe-mujoco` command line: it parses arguments, calls pe_mujoco.study and prints.

Subcommands are rows of SUBCOMMANDS (name, help, examples, arguments, run); a new one is one
more `@subcommand(...)`-decorated function.

Errors a user can cause, and OS errors a user can fix (permission denied, a full disk, a file
where a folder should be...), print exactly one line on stderr and exit with status 2, from every
subcommand; no traceback (PE_MUJOCO_DEBUG=1 shows it). Arguments are validated before any work
(see pe_mujoco.study.runs.validation); `args.given` holds the options given on the command line
(not defaulted), so --resume can refuse flags that differ from the saved configuration.
"""
from __future__ import annotations

import argparse
import os
import sys
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from .core.errors import ConfigError, UserError


@dataclass(frozen=True)
class Subcommand:
    name: str
    help: str
    examples: tuple[str, ...]
    arguments: Callable[[argparse.ArgumentParser], None]     # adds the subcommand's options
    run: Callable[[argparse.Namespace], int]                 # the exit status


SUBCOMMANDS: dict[str, Subcommand] = {}


def subcommand(name: str, help: str, *examples: str, arguments: Callable[[argparse.ArgumentParser], None]):
    """Register `run(args) -> exit status` as the subcommand `name` (in the order registered)."""
    def register(run):
        SUBCOMMANDS[name] = Subcommand(name, help, examples, arguments, run)
        return run
    return register


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error in one line (and points at --help)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _override(text: str):
    key, sep, value = text.partition("=")
    if not sep or not key:
        raise argparse.ArgumentTypeError(f"--set takes KEY=VALUE (for example game.capture_radius=0.2), got {text!r}")
    import json
    try:
        parsed = json.loads(value)
    except json.JSONDecodeError:
        parsed = value
    if isinstance(parsed, list):
        parsed = tuple(parsed)
    return key, parsed


def _common(parser: argparse.ArgumentParser, *, out_default: str | None, study: bool = False) -> None:
    if study:           # kept (refused with a pointer) so that argparse does not read --seed as --seeds
        parser.add_argument("--mode", default=None, help="not a study option (refused): use --modes")
        parser.add_argument("--seed", type=int, default=None, help="not a study option (refused): use --seeds N (seeds 0..N-1)")
    else:
        parser.add_argument("--mode", default="kinematic", help="simulation mode: kinematic (the paper's ideal model) or physics (MuJoCo)")
        parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--out", default=out_default, help="output folder" + (f" (default {out_default})" if out_default else ""))
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    parser.add_argument("--set", dest="overrides", action="append", type=_override, default=[], metavar="KEY=VALUE",
                        help="override a parameter, e.g. --set game.capture_radius=0.2 --set stage2.iterations=50")


def _video_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--camera", default="follow",
                        help="follow (top view keeping both cars in frame), chase, or a model camera (top, evader/chase)")
    parser.add_argument("--quality", default="fast", help="fast (no shadows, reflections or multisampling), default, high")
    parser.add_argument("--fps", type=float, default=None, help="frames per second (default 1/T: one frame per period, real time)")
    parser.add_argument("--width", type=int, default=640, help="frame width in pixels (default 640)")
    parser.add_argument("--height", type=int, default=480, help="frame height in pixels (default 480)")
    parser.add_argument("--gl", default="auto", help="headless OpenGL: auto (EGL, else OSMesa), egl, osmesa")
    parser.add_argument("--video-seconds", type=float, default=None, help="cut the video after this many seconds of game")


def _video_settings(args) -> dict:
    from .study.runs.validation import check_video
    return check_video(dict(camera=args.camera, quality=args.quality, fps=args.fps, width=args.width,
                            height=args.height, max_seconds=args.video_seconds))


def _log(args):
    return (lambda *a: None) if args.quiet else print


def _config(args, scale: str, *, teams: bool = False):
    from .core.config import preset
    from .study.runs.validation import apply_overrides
    return apply_overrides(preset(scale, seed=args.seed, mode=args.mode), dict(args.overrides), teams=teams)


def _given(args) -> set:
    return getattr(args, "given", set())


def _reproduce_config(args):
    """The run's configuration; with --resume the saved one, and any --seed, --mode, --scale or
    --set given that would change it is refused, naming the flags."""
    if not args.resume:
        return _config(args, args.scale, teams=True)             # one run learns team games too
    from .study.runs import outdir
    from .study.runs.validation import apply_overrides
    from .study.studies.reproduce import resume_config
    saved = resume_config(Path(args.out))
    given = {flag: getattr(args, name) for flag, name in (("--seed", "seed"), ("--mode", "mode"), ("--scale", "scale"))
             if name in _given(args)}
    if "overrides" in _given(args):
        given["--set"] = dict(args.overrides)
    conflicts = outdir.resume_conflicts(saved, given)
    if conflicts:
        raise ConfigError(f"--resume continues the run in {args.out} with its saved config.json, and these flags differ "
                          f"from it: {'; '.join(conflicts)}. Drop them, or start over without --resume")
    threads = {k: v for k, v in dict(args.overrides).items() if k == "physics.threads"}
    return apply_overrides(saved, threads, teams=True)


# --- reproduce ------------------------------------------------------------------------------------
def _reproduce_arguments(parser) -> None:
    _common(parser, out_default="runs/reproduce")
    parser.add_argument("--scale", default="paper", help="paper (Table I budgets) or quick (~10x smaller)")
    parser.add_argument("--no-video", action="store_true", help="skip the video of QLBGFC from the evaluation start")
    parser.add_argument("--resume", action="store_true",
                        help="continue the interrupted run in --out from its checkpoints (with its saved config)")
    parser.add_argument("--seeds", type=int, default=None,
                        help="run seeds 0 ... K-1 as jobs into --out/seed_N, then --out/summary.json and summary.md "
                             "(200 held-out starts, means over seeds); without it, one run of --seed")
    parser.add_argument("--jobs", type=int, default=None, help="with --seeds: parallel seeds on the local backend (default: all cores)")
    parser.add_argument("--backend", default=None, help="with --seeds: local (a process pool here, default) or ray")
    parser.add_argument("--address", default=None, help="with --seeds --backend ray: the cluster address (default: a local Ray)")
    _video_options(parser)


@subcommand("reproduce", "train all four techniques and regenerate the paper's figures and tables",
            "pe-mujoco reproduce --out runs/paper --scale paper --seed 0",
            "pe-mujoco reproduce --out runs/seeds10 --seeds 10 --no-video --quiet", arguments=_reproduce_arguments)
def cmd_reproduce(args) -> int:
    if args.seeds is not None:
        return _reproduce_seeds(args)
    if args.jobs is not None or args.backend is not None or args.address is not None:
        raise ConfigError("--jobs, --backend and --address go with --seeds")
    config = _reproduce_config(args)                      # validated before any work
    video = _reproduce_video(args)
    from .study.pipeline import techniques as tech
    from .study.studies.reproduce import run
    results = run(config, Path(args.out), quiet=args.quiet, log=_log(args), video=video, resume=args.resume)
    times = results["learning_time_s"]
    failures = results.get("failures", {})
    capture = ", ".join(f"{k} {'FAILED (not a result)' if k in failures else 'escape' if v is None else f'{v:.2f} s'}"
                        for k, v in results["capture_time_s"].items())
    team = results.get("team")
    where = (f"{team['pursuers']}v{team['evaders']}, the team's capture time" if team
             else f"capture from {tuple(results['eval_start'])}")
    print(f"reproduce ({results['mode']}, {results['scale']}, seed {results['seed']}): QLBGFC learned in "
          f"{tech.qlbgfc_wall_s(times):.1f} s, "
          f"reward-based GA in {times['reward_ga']:.1f} s; "
          f"{where}: {capture}. Report: {Path(args.out) / 'report.md'}")
    if failures:                            # a failed game is not a result: say so in the exit status too (as play)
        print(f"pe-mujoco reproduce: {len(failures)} evaluation game(s) failed ({', '.join(sorted(failures))}): "
              "not results; exit status 1", file=sys.stderr)
        return 1
    return 0


def _reproduce_video(args) -> dict | None:
    """The validated video settings of `reproduce`, or None (--no-video, or no GL back-end: a warning)."""
    video = None if args.no_video else _video_settings(args)
    if video is not None:
        from .envs import gl
        try:
            gl.configure(args.gl)
        except gl.RenderingUnavailable as error:
            print(f"pe-mujoco reproduce: warning: no video ({error})", file=sys.stderr)
            video = None
    return video


def _reproduce_seeds(args) -> int:
    """reproduce --seeds K: seeds 0 ... K-1 as jobs (pe_mujoco.study.studies.seeds), then the summary."""
    from .study.reports.seeds import failure_lead, headline
    from .study.runs.validation import check_jobs, check_seeds
    from .study.studies import seeds
    check_seeds(args.seeds)
    if args.jobs is not None:
        check_jobs(args.jobs)
    if "seed" in _given(args):
        raise ConfigError("--seeds K runs seeds 0 ... K-1; --seed N is for one run")
    if args.resume:
        given = [flag for flag, name in (("--mode", "mode"), ("--scale", "scale"), ("--set", "overrides")) if name in _given(args)]
        if given:
            raise ConfigError(f"--resume continues the study in {args.out} with its saved seeds.json; drop {', '.join(given)}")
    else:
        _config(args, args.scale, teams=True)             # validates scale, mode and --set before any work
    video = _reproduce_video(args)
    summary = seeds.run(Path(args.out), seeds=args.seeds, scale=args.scale, mode=args.mode, overrides=dict(args.overrides),
                        backend=args.backend or "local", address=args.address, workers=args.jobs, video=video,
                        quiet=args.quiet, log=_log(args), resume=args.resume)
    print(f"reproduce ({summary['mode']}, {summary['scale']}, {len(summary['seeds'])} seeds): "
          + " ".join(line.lstrip("- ").replace("**", "") for line in headline(summary)[:1 + bool(failure_lead(summary))])
          + f" Summary: {Path(args.out) / 'summary.md'}")
    return 1 if failure_lead(summary) else 0    # failed games: results written, but not all of them are results


# --- play -----------------------------------------------------------------------------------------
def _play_arguments(parser) -> None:
    _common(parser, out_default=None)
    parser.add_argument("--pursuer", default="classical", help="classical, or a saved policy file (policies/*.json of a run)")
    parser.add_argument("--evader", default="classical", help="classical, sharp-turn, or a saved policy file")
    parser.add_argument("--start", nargs=2, type=float, metavar=("X", "Y"), default=None,
                        help="evader start (default 6 7); in a team game the evaders' formation centre")
    parser.add_argument("--pursuers", type=int, default=None, help="team size n (the same as --set game.pursuers=N)")
    parser.add_argument("--evaders", type=int, default=None, help="team size m (the same as --set game.evaders=M)")
    parser.add_argument("--max-plays", type=int, default=6000, help="horizon in control periods (default 6000 = 600 s)")
    parser.add_argument("--video", default=None, help="render the game to a .mp4 or .gif file")
    parser.add_argument("--compare-modes", action="store_true",
                        help="play in kinematic and physics mode; with --video, side by side (kinematic left)")
    parser.add_argument("--viewer", action="store_true",
                        help="show the game live in MuJoCo's viewer, in real time (needs a display); ends at capture or --max-plays")
    _video_options(parser)


@subcommand("play", "play one game between two policies and plot the paths",
            "pe-mujoco play --pursuer classical --evader sharp-turn --start 6 7 --out runs/play",
            "pe-mujoco play --pursuer runs/paper/policies/qlbgfc_pursuer.json --evader runs/paper/policies/qlbgfc_evader.json",
            arguments=_play_arguments)
def cmd_play(args) -> int:
    from .core.config import RunConfig
    from .study.runs import outdir, validation
    from .study.studies import play
    validation.check_plays("--max-plays", args.max_plays)
    validation.check_start(args.start)
    if args.out is not None:
        outdir.check_folder(args.out)
    video = None
    if args.video:
        play.check_video_path(args.video)
        video = _video_settings(args)
        from .envs import gl
        gl.configure(args.gl)
    overrides = dict(args.overrides)
    for name in ("pursuers", "evaders"):
        value = getattr(args, name)
        if value is not None:
            if f"game.{name}" in overrides and overrides[f"game.{name}"] != value:
                raise ConfigError(f"--{name} {value} and --set game.{name}={overrides[f'game.{name}']} disagree: give one")
            overrides[f"game.{name}"] = value
    config = validation.apply_overrides(RunConfig(mode=args.mode, seed=args.seed, eval_plays=args.max_plays), overrides,
                                        teams=True)
    if args.viewer:
        return _play_live(args, config)
    played = play.play(config, args.pursuer, args.evader, start=args.start,
                       modes=["kinematic", "physics"] if args.compare_modes else None,
                       out=Path(args.out) if args.out is not None else None, video=args.video, video_settings=video,
                       quiet=args.quiet)
    labels, games = played["labels"], played["games"]
    size = f" {config.game.pursuers}v{config.game.evaders}" if config.game.is_team else ""
    for game in games:
        print(f"{labels[0]} vs {labels[1]}{size} from {played['start']} ({game.mode}): {game.outcome}")
    failed = any(game.failure for game in games)
    if args.out is not None:
        out = Path(args.out)
        print(f"wrote {out / 'paths.png'}, {out / 'trajectory.npz'}, {out / 'play.json'}")
    if args.video:
        print(f"wrote {played['written'][-1]} ({played['video_frames']} frames"
              f"{', kinematic left, physics right' if len(games) > 1 else ''})")
    return 1 if failed else 0               # a failed game is not a result: say so in the exit status too


def _play_live(args, config) -> int:
    """`play --viewer`: one live game in MuJoCo's viewer (a missing display is a one-line error)."""
    if args.compare_modes or args.video:
        raise ConfigError("--viewer shows one live game: leave out --compare-modes and --video")
    from .control.policy_files import load_policy
    from .core.config import EVADER, PURSUER
    from .envs.viewer import run_viewer
    if args.start is not None and config.game.is_team:
        import dataclasses
        config = dataclasses.replace(config, game=dataclasses.replace(config.game, eval_evader_start=tuple(args.start)))
    start = args.start if args.start is not None else config.game.eval_evader_start
    result = run_viewer(load_policy(args.pursuer, PURSUER, config.game), load_policy(args.evader, EVADER, config.game),
                        mode=config.mode, evader_start=(start[0], start[1], config.game.evader_heading),
                        max_plays=args.max_plays, game=config.game)
    if result["failed"]:
        outcome = f"FAILED after {result['time']:.2f} s: {result['failure_reason']} (not a result)"
    elif result["captured"]:
        outcome = f"captured at {result['time']:.2f} s"
    else:
        outcome = f"no capture within {result['time']:.2f} s" + (" (window closed)" if result["closed"] else "")
    print(f"{args.pursuer} vs {args.evader} ({config.mode}, viewer): {outcome}")
    return 1 if result["failed"] else 0


# --- compare / sweep ------------------------------------------------------------------------------
def _comma_list(name: str, allowed):
    def parse(text: str) -> list[str]:
        items = [item.strip() for item in text.split(",") if item.strip()]
        unknown = [item for item in items if item not in allowed]
        if not items or unknown:
            raise argparse.ArgumentTypeError(f"{name} must be a comma-separated list of {list(allowed)}, got {text!r}")
        return list(dict.fromkeys(items))
    return parse


def _runner_arguments(parser, horizon_default: float | None = 60.0,
                      horizon_help: str = "seconds per evaluation game (default 60)") -> None:
    """The options of a study of jobs (compare, sweep, teams): scale, backend, jobs, horizon, resume."""
    parser.add_argument("--scale", default="quick", help="quick (default) or paper")
    parser.add_argument("--backend", default="local", help="local (a process pool here, default) or ray")
    parser.add_argument("--address", default=None, help="Ray cluster address (default: start a local Ray)")
    parser.add_argument("--jobs", type=int, default=None, help="parallel jobs for the local backend (default: all cores)")
    parser.add_argument("--horizon", type=float, default=horizon_default, help=horizon_help)
    parser.add_argument("--resume", action="store_true", help="keep the finished jobs in --out and run only the rest")
    parser.add_argument("--dry-run", action="store_true",
                        help="print the study's estimated time (rates from a tiny run of each kind of job here, "
                             "seconds) and exit: nothing is run or written")


def _study_arguments(out_default: str):
    def add(parser) -> None:
        from .core.config import MODES
        from .study.pipeline.techniques import LEARNED
        _common(parser, out_default=out_default, study=True)
        parser.add_argument("--seeds", type=int, default=5, help="seeds per technique and mode (default 5)")
        parser.add_argument("--techniques", type=_comma_list("--techniques", LEARNED), default=list(LEARNED),
                            help="comma-separated: " + ", ".join(LEARNED) + " (default all; classical is always evaluated)")
        parser.add_argument("--modes", type=_comma_list("--modes", MODES), default=list(MODES),
                            help="comma-separated: " + ", ".join(MODES) + " (default both)")
        _runner_arguments(parser)
    return add


def _log_estimate(log, resume: bool):
    """compare.run's before_jobs: log the study's estimated time (one line) before its first job."""
    def before_jobs(study) -> None:
        from .study.bench.estimate import study_estimate
        try:
            log(study_estimate(study, resume=resume).line())
        except Exception as error:          # an estimate that cannot be made must not stop the study
            log(f"no time estimate ({type(error).__name__}: {error})")
    return before_jobs


def _print_estimate(study, title: str, resume: bool) -> int:
    """A study's --dry-run: its estimated time, then each kind of job's (nothing run or written)."""
    from .study.bench.estimate import study_estimate
    lines = study_estimate(study, resume=resume).lines()
    print(f"{title}: {lines[0]}")
    for line in lines[1:]:
        print("  " + line)
    print("  nothing was run or written; drop --dry-run to run it")
    return 0


def cmd_compare(args) -> int:
    from .core.config import preset
    from .study.reports.compare import failure_lead, reading
    from .study.studies.compare import run
    if args.seed is not None:
        raise ConfigError(f"{args.command} has no --seed: --seeds N runs seeds 0..N-1 (got --seed {args.seed})")
    if args.mode is not None:
        raise ConfigError(f"{args.command} has no --mode: use --modes (comma-separated: kinematic,physics), got --mode {args.mode}")
    preset(args.scale)                                    # validates the scale before any work
    if args.dry_run:
        from .study.studies.compare import dry_run
        study = dry_run(Path(args.out), seeds=args.seeds, scale=args.scale, techniques=args.techniques, modes=args.modes,
                        backend=args.backend, address=args.address, workers=args.jobs, horizon_s=args.horizon,
                        overrides=dict(args.overrides), resume=args.resume)
        return _print_estimate(study, f"{args.command} --dry-run ({args.seeds} seeds, {args.scale}, "
                                      f"{', '.join(args.techniques)} in {', '.join(args.modes)})", args.resume)
    results = run(Path(args.out), seeds=args.seeds, scale=args.scale, techniques=args.techniques, modes=args.modes,
                  backend=args.backend, address=args.address, workers=args.jobs, horizon_s=args.horizon,
                  overrides=dict(args.overrides), quiet=args.quiet, log=_log(args), resume=args.resume,
                  before_jobs=None if args.quiet else _log_estimate(_log(args), args.resume))
    lead = failure_lead(results)
    print(f"{args.command} ({args.backend}, {args.seeds} seeds, {args.scale}, {', '.join(args.techniques)} in "
          f"{', '.join(args.modes)}): " + " ".join(line.lstrip("- ").replace("**", "") for line in (lead + reading(results))[:2])
          + f" Results: {Path(args.out) / 'results.json'}, report: {Path(args.out) / 'report.md'}")
    return 1 if lead else 0                 # failed games: results written, but not all of them are results


subcommand("compare", "train every technique in each mode over seeds; evaluate in each; statistics (local or Ray)",
           "pe-mujoco compare --out runs/compare --seeds 3 --scale quick --jobs 2",
           "pe-mujoco compare --out runs/compare_paper --seeds 3 --scale paper --dry-run",
           arguments=_study_arguments("runs/compare"))(cmd_compare)
subcommand("sweep", "the same study as compare (another name, another default --out): technique x mode x seed jobs, "
           "locally or on a Ray cluster",
           "pe-mujoco sweep --seeds 4 --techniques qlbgfc,reward_ga --modes kinematic --out runs/sweep --backend ray",
           arguments=_study_arguments("runs/sweep"))(cmd_compare)


# --- teams ----------------------------------------------------------------------------------------
def _teams_arguments(parser) -> None:
    from .core.config import MODES
    from .study.pipeline.techniques import LEARNED
    from .study.studies.teams import EVADER_KINDS, SIZES
    _common(parser, out_default="runs/teams", study=True)
    parser.add_argument("--sizes", default=",".join(SIZES), help="comma-separated team sizes (default " + ",".join(SIZES) + ")")
    parser.add_argument("--seeds", type=int, default=3, help="seeds per size, technique and mode (default 3)")
    parser.add_argument("--techniques", type=_comma_list("--techniques", LEARNED), default=list(LEARNED),
                        help="comma-separated: " + ", ".join(LEARNED) + " (default all; the classical team always plays)")
    parser.add_argument("--modes", type=_comma_list("--modes", MODES), default=list(MODES),
                        help="comma-separated training and evaluation modes (default both; physics is evaluated with "
                             "the cars passing through each other and colliding)")
    parser.add_argument("--evaders", type=_comma_list("--evaders", EVADER_KINDS), default=list(EVADER_KINDS),
                        help="comma-separated evaders the pursuers meet: " + ", ".join(EVADER_KINDS) + " (default all)")
    parser.add_argument("--starts", type=int, default=None,
                        help="held-out team starts per size (default 10 at --scale quick, 40 at paper)")
    _runner_arguments(parser, horizon_default=None,
                      horizon_help="seconds per evaluation game (default 30 at --scale quick, 60 at paper)")


@subcommand("teams", "what team size changes: each technique trained and evaluated in n-versus-m games over seeds",
            "pe-mujoco teams --out runs/teams --scale quick --seeds 3",
            "pe-mujoco teams --out runs/teams_paper --scale paper --seeds 5 --modes kinematic --sizes 1v1,2v1,3v1,2v2",
            "pe-mujoco teams --out runs/teams --dry-run       # the study's estimated time, nothing run",
            arguments=_teams_arguments)
def cmd_teams(args) -> int:
    from .core.config import preset
    from .study.reports.teams import reading
    from .study.studies.teams import run
    if args.seed is not None:
        raise ConfigError(f"teams has no --seed: --seeds N runs seeds 0..N-1 (got --seed {args.seed})")
    if args.mode is not None:
        raise ConfigError(f"teams has no --mode: use --modes (comma-separated: kinematic,physics), got --mode {args.mode}")
    preset(args.scale)
    sizes = [size.strip() for size in args.sizes.split(",") if size.strip()]
    arguments = dict(sizes=sizes, seeds=args.seeds, scale=args.scale, modes=args.modes, techniques=args.techniques,
                     evaders=args.evaders, starts=args.starts, horizon_s=args.horizon, backend=args.backend,
                     address=args.address, workers=args.jobs, overrides=dict(args.overrides))
    if args.dry_run:
        from .study.studies.teams import dry_run
        study = dry_run(Path(args.out), resume=args.resume, **arguments)
        return _print_estimate(study, f"teams --dry-run ({args.seeds} seeds, {args.scale}, sizes {', '.join(sizes)} in "
                                      f"{', '.join(args.modes)})", args.resume)
    # no estimate before the jobs (its calibration, a tiny run of each of 28 kinds of job, costs about
    # 30 s, 5% of a quick study): --dry-run prints it, and the runner's ETA follows every finished job
    results = run(Path(args.out), quiet=args.quiet, resume=args.resume, log=_log(args), **arguments)
    first = [line.lstrip("- ") for line in reading(results)[2:3]]
    print(f"teams ({args.seeds} seeds, {args.scale}, sizes {', '.join(sizes)} in {', '.join(args.modes)}): "
          + " ".join(first) + f" Results: {Path(args.out) / 'results.json'}, report: {Path(args.out) / 'report.md'}")
    return 0


# --- bench ----------------------------------------------------------------------------------------
def _bench_arguments(parser) -> None:
    _common(parser, out_default=None)
    parser.add_argument("--scale", default="paper", help="paper or quick")
    parser.add_argument("--first-run", action="store_true",
                        help="only time `pe-mujoco reproduce --out DIR` (at --scale) twice, the first time with an empty "
                             "numba cache (kernels compiled), and print the ratio (target <= 2x)")
    parser.add_argument("--teams", action="store_true",
                        help="only team games: game-plays/s (and per robot) for 1v1 against 3v1 in both modes, the "
                             "physics batch's closed loop against open-loop mujoco.batch, and QLBGFC for 2v1 next to 1v1 "
                             "at --scale (about a minute)")
    parser.add_argument("--vector", action="store_true",
                        help="only the vector environments: env-steps/s of pe_mujoco.vector against B in both modes, "
                             "beside gymnasium.make_vec of the single env and open-loop mujoco.batch (a few minutes)")


@subcommand("bench", "time each learning stage against the paper's, and the fast paths as ratios",
            "pe-mujoco bench --scale paper", "pe-mujoco bench --first-run --scale quick", "pe-mujoco bench --vector",
            "pe-mujoco bench --teams",
            arguments=_bench_arguments)
def cmd_bench(args) -> int:
    if "out" in _given(args) and not args.first_run:
        raise ConfigError("bench writes no files (it prints its table): drop --out")
    if args.first_run:
        return _bench_first_run(args)
    if args.teams:
        from .study.bench.teams import format_team_rates, team_rates
        print(format_team_rates(team_rates(_config(args, args.scale).physics, scale=args.scale)))
        return 0
    if args.vector:
        from .study.bench.vector import format_vector_rates, vector_rates
        print(format_vector_rates(vector_rates(physics=_config(args, args.scale).physics, log=_log(args))))
        return 0
    from .envs import gl
    try:
        gl.configure("auto")
    except gl.RenderingUnavailable:
        pass                                # bench reports rendering as not measured
    from .study.bench.speed import run_bench
    run_bench(_config(args, args.scale), quiet=args.quiet)
    return 0


def _bench_first_run(args) -> int:
    """bench --first-run: the README's main command twice, the first time compiling numba's kernels."""
    from .core.config import preset
    from .study.bench import first_run
    extra = [flag for flag, name in (("--seed", "seed"), ("--mode", "mode"), ("--set", "overrides"), ("--out", "out"))
             if name in _given(args)]
    if extra:
        raise ConfigError(f"--first-run times the README's command `pe-mujoco reproduce --out DIR` as it is (--scale "
                         f"aside): drop {', '.join(extra)}")
    preset(args.scale)                                    # validates the scale before any work
    print(first_run.summary_line(first_run.measure(args.scale, log=_log(args))))
    return 0


# --- models ---------------------------------------------------------------------------------------
MODELS_PARTS = ("all", "bounds", "steady")


def _models_arguments(parser) -> None:
    parser.add_argument("--out", default=None, help="also write results.json (every model's options, cost, bounds and "
                                                    "steady states) and table.md into this folder")
    parser.add_argument("--rounds", type=int, default=3, help="cost measurements per model, taken in turn (default 3)")
    parser.add_argument("--part", default="all", help="all (default), bounds (cost and the eq. (1) bounds at the paper's "
                                                      "speeds, where tyres grip) or steady (every model's steady states "
                                                      "on the grid against the converged reference)")
    parser.add_argument("--check", action="store_true", help="steady: also run the converged reference at half its step "
                                                            "and at 10x its impratio, against itself (the check that it "
                                                            "is converged)")
    parser.add_argument("--quiet", action="store_true", help="no progress lines")


@subcommand("models", "the physics model's cost against its fidelity: each MuJoCo choice changed alone from the "
            "preset exact, with its throughput and the four eq. (1) bounds where tyres grip, and every model's "
            "steady states on the grid against the converged reference where they slide",
            "pe-mujoco models", "pe-mujoco models --out runs/models --rounds 5",
            "pe-mujoco models --part steady --check --out runs/steady", arguments=_models_arguments)
def cmd_models(args) -> int:
    import dataclasses
    import platform

    import mujoco

    from .core import files as storage
    from .core.config import GameConfig
    from .study.reports.models import table_markdown
    from .study.reports.steady import steady_markdown
    from .study.runs import outdir
    from .study.studies import fidelity
    if not isinstance(args.rounds, int) or not 1 <= args.rounds <= 100:
        raise ConfigError(f"--rounds must be an integer in [1, 100], got {args.rounds!r}")
    if args.part not in MODELS_PARTS:
        raise ConfigError(f"--part must be one of {list(MODELS_PARTS)}, got {args.part!r}")
    if args.check and args.part == "bounds":
        raise ConfigError("--check checks the steady states' reference: drop it with --part bounds")
    out = outdir.check_folder(args.out) if args.out else None
    results, texts = {}, []
    if args.part in ("all", "bounds"):
        table = fidelity.model_table(rounds=args.rounds, log=_log(args))
        results.update({**table, "rounds": args.rounds})
        texts.append(table_markdown(table))
    if args.part in ("all", "steady"):
        results["steady"] = fidelity.steady_table(check=args.check, log=_log(args))
        texts.append(steady_markdown(results["steady"]))
    text = "\n".join(texts)
    print(text, end="")
    if out is not None:
        settings = {"rounds": args.rounds, "part": args.part, "check": args.check}
        with outdir.door(out, "models", settings=settings, resume=False, log=_log(args)):
            storage.write_json(out / "results.json", {**results, "part": args.part,
                                                      "game": dataclasses.asdict(GameConfig()),
                                                      "mujoco": mujoco.__version__, "machine": platform.platform(),
                                                      "cpu_count": os.cpu_count()})
            storage.write_text(out / "table.md", text)
        print(f"models: {out / 'results.json'}, {out / 'table.md'}")
    return 0


# --- regimes --------------------------------------------------------------------------------------
def _grid_item(text: str):
    from .study.studies.regimes import parse_grid_item
    try:
        return parse_grid_item(text)
    except ValueError as error:
        raise argparse.ArgumentTypeError(str(error)) from None


def _regimes_arguments(parser) -> None:
    _common(parser, out_default="runs/regimes")
    parser.add_argument("--grid", action="append", type=_grid_item, default=[], metavar="KEY=V1,V2,...",
                        help="one grid axis: physics.NAME, game.NAME or speed_scale (multiplies both speeds); repeat "
                             "for more axes (default --grid physics.friction=1.2,0.4,0.1 --grid speed_scale=1,2,4)")
    parser.add_argument("--policies", default=None, metavar="RUN_DIR",
                        help="the learned pairs: a reproduce run's RUN_DIR (RUN_DIR/policies/*.json); default: trained once "
                             "here in kinematic mode at the quick scale into OUT/policies/; 'none': the classical pair only")
    parser.add_argument("--preset", default="quick", help="quick (13 starts, 60 s games, default) or full (25 starts, 120 s)")
    parser.add_argument("--starts", type=int, default=None, help="evader starts per grid point (default: the preset's)")
    parser.add_argument("--horizon", type=float, default=None, help="seconds per game (default: the preset's)")
    parser.add_argument("--backend", default="local", help="local (a process pool here, default) or ray")
    parser.add_argument("--address", default=None, help="Ray cluster address (default: start a local Ray)")
    parser.add_argument("--jobs", type=int, default=None, help="grid points at once on the local backend (default: all cores)")
    parser.add_argument("--resume", action="store_true",
                        help="keep the finished grid points in --out and run only the rest (same settings); without it "
                             "the earlier outputs in --out are moved aside")


def cmd_regimes(args) -> int:
    from .study.reports.regimes import point_reading
    from .study.runs import jobs as job_runner
    from .study.studies.regimes import run
    if "mode" in _given(args):
        raise ConfigError("regimes plays every grid point in both modes (and trains in kinematic mode): drop --mode")
    job_runner.check_backend(args.backend, args.address)
    submit = job_runner.submitter(args.backend, args.address, quiet=args.quiet)
    try:
        study = run(Path(args.out), grid=dict(args.grid) or None, policies=args.policies, preset=args.preset,
                    starts=args.starts, horizon_s=args.horizon, workers=args.jobs, quiet=args.quiet, submit=submit,
                    base=dict(args.overrides), seed=args.seed, log=_log(args), resume=args.resume)
    finally:
        job_runner.shutdown(args.backend, args.address)
    for point in study["points"]:
        print("- " + point_reading(point).replace("**", ""))
    out = Path(args.out)
    print(f"Results: {out / 'results.json'}, report: {out / 'report.md'}, figures: {out / 'figures'}")
    return 0


subcommand("regimes", "where the ideal model fails: a grid over physics and game parameters, both modes, with statistics",
           "pe-mujoco regimes --out runs/regimes --grid physics.friction=1.2,0.4,0.1 --grid speed_scale=1,2,4",
           "pe-mujoco regimes --out runs/regimes_steer --grid physics.steer_rate_limit=null,1,0.25 --grid speed_scale=1,2,4",
           arguments=_regimes_arguments)(cmd_regimes)


# --- the parser -----------------------------------------------------------------------------------
EXAMPLES = {name: "example: " + command.examples[0] for name, command in SUBCOMMANDS.items()}
COMMANDS = {name: command.run for name, command in SUBCOMMANDS.items()}


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="pe-mujoco",
                     description="Pursuit-evasion of two car-like robots that learn their steering (Desouky & Schwartz, SMC 2009).")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for command in SUBCOMMANDS.values():
        epilog = "example: " + "\n         ".join(command.examples)
        command.arguments(sub.add_parser(command.name, help=command.help, epilog=epilog,
                                         formatter_class=argparse.RawDescriptionHelpFormatter))
    return parser


def _given_options(argv: list[str]) -> set[str]:
    """The dests of the options given on the command line (a second parse with no defaults)."""
    parser = build_parser()
    parsers = [parser]
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            parsers += list(action.choices.values())
    for each in parsers:
        for action in each._actions:
            if not isinstance(action, (argparse._SubParsersAction, argparse._HelpAction)):
                action.default = argparse.SUPPRESS
    return set(vars(parser.parse_args(argv))) - {"command"}


def _os_error_text(error: OSError) -> str:
    if error.strerror is None:                # our own messages (e.g. FileNotFoundError("nothing to resume..."))
        return str(error) or type(error).__name__
    hint = {28: " (the disk is full: free some space or choose another --out)",
            13: " (choose a folder you can write to)", 1: " (choose a folder you can write to)",
            30: " (a read-only filesystem: choose another --out)"}.get(error.errno, "")
    where = "" if error.filename is None else f": {error.filename}" + (f" -> {error.filename2}" if error.filename2 else "")
    return f"{error.strerror}{where}{hint}"


def error_line(error: BaseException) -> str:
    """The one line a user sees for an error."""
    if isinstance(error, OSError):
        text = _os_error_text(error)
    elif isinstance(error, MemoryError):
        text = "out of memory" + (f" ({error})" if str(error) else "") + "; ask for less (--seeds, --max-plays, --set sizes)"
    else:
        text = str(error) or type(error).__name__
    return " ".join(text.split())


# The project's own errors (a bad option, file or folder: core.errors.UserError and its kinds), the
# machine's (OSError: a full disk, a folder that cannot be written) and MemoryError are a user's to
# act on: one line, exit 2. Anything else is a bug and keeps its traceback.
USER_ERRORS = (UserError, OSError, MemoryError)


def _warning_line(command: str):
    """warnings.showwarning for the CLI: one line per warning, `pe-mujoco <command>: warning: ...`
    (a warning is a note to act on, not a place in the source), each distinct one once."""
    def show(message, category, filename, lineno, file=None, line=None) -> None:
        print(f"pe-mujoco {command}: warning: {' '.join(str(message).split())}", file=file or sys.stderr)
    return show


def _quiet_absl(quiet: bool) -> None:
    """dm_control logs a diverging world's MuJoCo warning through absl once per world and step,
    thousands of lines in a study; the world is already recorded as a failed game with its reason.
    Show the first such line only (none with --quiet)."""
    import logging

    class FirstOnly(logging.Filter):
        shown = False

        def filter(self, record: logging.LogRecord) -> bool:
            if quiet or FirstOnly.shown:
                return False
            FirstOnly.shown = True
            record.msg = f"{record.msg} (further such warnings are not shown; the world ends as a failed game)"
            return True

    logger = logging.getLogger("absl")
    logger.filters = [f for f in logger.filters if type(f).__name__ != "FirstOnly"]
    logger.addFilter(FirstOnly())


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    args = parser.parse_args(argv)
    args.given = _given_options(argv)
    warnings.simplefilter("default")
    warnings.filterwarnings("ignore", category=DeprecationWarning)      # for developers, not a user's error line
    warnings.filterwarnings("ignore", category=ResourceWarning)        # e.g. a file a refused checkpoint left open
    warnings.showwarning = _warning_line(args.command)
    _quiet_absl(getattr(args, "quiet", False))
    try:
        if getattr(args, "out", None) is not None and not str(args.out).strip():
            from .study.runs.outdir import check_folder
            check_folder(args.out)                  # --out "": one line, never the current folder
        return SUBCOMMANDS[args.command].run(args)
    except USER_ERRORS as error:
        if os.environ.get("PE_MUJOCO_DEBUG"):
            raise
        print(f"pe-mujoco {args.command}: error: {error_line(error)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"pe-mujoco {args.command}: interrupted; finished files are kept in the output folder", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
