"""The `pe-mujoco` command line: reproduce, play, bench.

Errors a user can cause print one line and exit with status 2; no traceback.
"""
from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

EXAMPLES = {
    "reproduce": "example: pe-mujoco reproduce --out runs/paper --scale paper --seed 0",
    "play": "example: pe-mujoco play --pursuer classical --evader sharp-turn --start 6 7 --out runs/play",
    "bench": "example: pe-mujoco bench --scale paper",
    "compare": "example: pe-mujoco compare --out runs/compare --seeds 3 --scale quick --jobs 2",
    "sweep": "example: pe-mujoco sweep --seeds 4 --techniques qlbgfc,reward_ga --modes kinematic --out runs/sweep --backend ray",
}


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


def _common(parser: argparse.ArgumentParser, *, out_default: str | None) -> None:
    parser.add_argument("--mode", default="kinematic", help="simulation mode: kinematic (the paper's ideal model) or physics (MuJoCo)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    parser.add_argument("--out", default=out_default, help="output folder" + (f" (default {out_default})" if out_default else ""))
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    parser.add_argument("--set", dest="overrides", action="append", type=_override, default=[], metavar="KEY=VALUE",
                        help="override a parameter, e.g. --set game.capture_radius=0.2 --set stage2.iterations=50")


def _video_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--camera", default="follow", help="follow (top view keeping both cars in frame), chase, or a model camera (top, evader/chase)")
    parser.add_argument("--quality", default="fast", help="fast (no shadows, reflections or multisampling), default, high")
    parser.add_argument("--fps", type=float, default=None, help="frames per second (default 1/T: one frame per period, real time)")
    parser.add_argument("--width", type=int, default=640, help="frame width in pixels (default 640)")
    parser.add_argument("--height", type=int, default=480, help="frame height in pixels (default 480)")
    parser.add_argument("--gl", default="auto", help="headless OpenGL: auto (EGL, else OSMesa), egl, osmesa")
    parser.add_argument("--video-seconds", type=float, default=None, help="cut the video after this many seconds of game")


def _video_settings(args) -> dict:
    from .envs.render import QUALITIES
    if args.quality not in QUALITIES:
        raise ValueError(f"--quality must be one of {list(QUALITIES)}, got {args.quality!r}")
    return dict(camera=args.camera, quality=args.quality, fps=args.fps, width=args.width, height=args.height,
                max_seconds=args.video_seconds)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="pe-mujoco", description="Pursuit-evasion of two car-like robots that learn their steering (Desouky & Schwartz, SMC 2009).")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    formatter = argparse.RawDescriptionHelpFormatter

    reproduce = sub.add_parser("reproduce", help="train all four techniques and regenerate the paper's figures and tables",
                               epilog=EXAMPLES["reproduce"], formatter_class=formatter)
    _common(reproduce, out_default="runs/reproduce")
    reproduce.add_argument("--scale", default="paper", help="paper (Table I budgets) or quick (~10x smaller)")
    reproduce.add_argument("--no-video", action="store_true", help="skip the video of QLBGFC from the evaluation start")
    reproduce.add_argument("--resume", action="store_true",
                           help="continue the interrupted run in --out from its checkpoints (with its saved config)")
    _video_options(reproduce)

    play = sub.add_parser("play", help="play one game between two policies and plot the paths",
                          epilog=EXAMPLES["play"] + "\n         pe-mujoco play --pursuer runs/paper/policies/qlbgfc_pursuer.json "
                          "--evader runs/paper/policies/qlbgfc_evader.json", formatter_class=formatter)
    _common(play, out_default=None)
    play.add_argument("--pursuer", default="classical", help="classical, or a saved policy file (policies/*.json of a run)")
    play.add_argument("--evader", default="classical", help="classical, sharp-turn, or a saved policy file")
    play.add_argument("--start", nargs=2, type=float, metavar=("X", "Y"), default=None, help="evader start (default 6 7)")
    play.add_argument("--max-plays", type=int, default=6000, help="horizon in control periods (default 6000 = 600 s)")
    play.add_argument("--video", default=None, help="render the game to a .mp4 or .gif file")
    play.add_argument("--compare-modes", action="store_true",
                      help="play in kinematic and physics mode; with --video, side by side (kinematic left)")
    _video_options(play)

    compare = sub.add_parser("compare", help="train every technique in both modes over seeds; evaluate in both; statistics",
                             epilog=EXAMPLES["compare"], formatter_class=formatter)
    _common(compare, out_default="runs/compare")
    compare.add_argument("--seeds", type=int, default=5, help="seeds per technique and mode (default 5)")
    compare.add_argument("--scale", default="quick", help="quick (default) or paper")
    compare.add_argument("--jobs", type=int, default=None, help="parallel jobs (default: all cores)")
    compare.add_argument("--horizon", type=float, default=60.0, help="seconds per evaluation game (default 60)")
    compare.add_argument("--resume", action="store_true", help="keep the finished jobs in --out and run only the rest")

    sweep = sub.add_parser("sweep", help="technique x mode x seed jobs, locally or on a Ray cluster, aggregated like compare",
                           epilog=EXAMPLES["sweep"], formatter_class=formatter)
    _common(sweep, out_default="runs/sweep")
    sweep.add_argument("--seeds", type=int, default=5, help="seeds per technique and mode (default 5)")
    sweep.add_argument("--techniques", default="qlambda,reward_ga,qlbgfc", help="comma-separated: qlambda, reward_ga, qlbgfc (classical is always evaluated)")
    sweep.add_argument("--modes", default="kinematic,physics", help="comma-separated: kinematic, physics")
    sweep.add_argument("--scale", default="quick", help="quick (default) or paper")
    sweep.add_argument("--backend", default="local", help="local (a process pool here) or ray")
    sweep.add_argument("--address", default=None, help="Ray cluster address (default: start a local Ray)")
    sweep.add_argument("--jobs", type=int, default=None, help="parallel jobs for the local backend (default: all cores)")
    sweep.add_argument("--horizon", type=float, default=60.0, help="seconds per evaluation game (default 60)")
    sweep.add_argument("--resume", action="store_true", help="keep the finished jobs in --out and run only the rest")

    bench = sub.add_parser("bench", help="time each learning stage against the paper's, and the fast paths as ratios",
                           epilog=EXAMPLES["bench"], formatter_class=formatter)
    _common(bench, out_default=None)
    bench.add_argument("--scale", default="paper", help="paper or quick")
    return parser


def _config(args, scale: str):
    from .core.config import preset, with_overrides
    return with_overrides(preset(scale, seed=args.seed, mode=args.mode), dict(args.overrides))


def cmd_reproduce(args) -> int:
    video = None if args.no_video else _video_settings(args)
    if video is not None:
        from .envs import gl
        try:
            gl.configure(args.gl)
        except gl.RenderingUnavailable as error:
            print(f"pe-mujoco reproduce: warning: no video ({error})", file=sys.stderr)
            video = None
    from .study.reproduce import run
    config = _config(args, args.scale)
    results = run(config, Path(args.out), quiet=args.quiet, log=(lambda *a: None) if args.quiet else print, video=video,
                  resume=args.resume)
    times = results["learning_time_s"]
    capture = ", ".join(f"{k} {'escape' if v is None else f'{v:.2f} s'}" for k, v in results["capture_time_s"].items())
    print(f"reproduce ({results['mode']}, {results['scale']}, seed {results['seed']}): QLBGFC learned in "
          f"{times['phase1'] + times['stage1'] + times['stage2']:.1f} s, reward-based GA in {times['reward_ga']:.1f} s; "
          f"capture from {tuple(results['eval_start'])}: {capture}. Report: {Path(args.out) / 'report.md'}")
    return 0


def cmd_play(args) -> int:
    import dataclasses

    from .study import figures
    from .control import policy_files
    from .core import files as storage
    from .core.config import EVADER, PURSUER, RunConfig, with_overrides
    if args.video:
        if Path(args.video).suffix.lower() not in (".mp4", ".gif"):
            raise ValueError(f"--video must end in .mp4 or .gif, got {args.video!r}")
        video = _video_settings(args)
        from .envs import gl
        gl.configure(args.gl)
    from .study.reproduce import evaluate_pair
    config = with_overrides(RunConfig(mode=args.mode, seed=args.seed, eval_plays=args.max_plays), dict(args.overrides))
    pursuer = policy_files.load_policy(args.pursuer, PURSUER, config.game)
    evader = policy_files.load_policy(args.evader, EVADER, config.game)
    start = tuple(args.start) if args.start else config.game.eval_evader_start
    labels = (policy_files.policy_label(args.pursuer), policy_files.policy_label(args.evader))
    modes = ["kinematic", "physics"] if args.compare_modes else [config.mode]
    games = []
    for mode in modes:
        capture, path = evaluate_pair(dataclasses.replace(config, mode=mode), pursuer, evader, start)
        outcome = f"captured at {capture:.2f} s" if capture is not None else f"evader escaped (no capture within {config.eval_plays * config.game.control_period:.0f} s)"
        print(f"{labels[0]} vs {labels[1]} from {start} ({mode}): {outcome}")
        games.append((path, capture, mode, outcome))
    if args.out:
        out = Path(args.out)
        storage.write_json(out / "play.json", {"pursuer": args.pursuer, "evader": args.evader, "start": list(start),
                                               "modes": modes, "capture_time_s": {m: c for _, c, m, _ in games},
                                               "config": config.to_dict()})
        storage.write_npz(out / "trajectory.npz", **{mode: path for path, _, mode, _ in games})
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots(figsize=(6, 5))
        for path, _, mode, _ in games:
            style = "--" if mode == "kinematic" and len(games) > 1 else "-"
            ax.plot(path[:, 0, 0], path[:, 0, 1], "r" + style, label=f"pursuer ({mode})")
            ax.plot(path[:, 1, 0], path[:, 1, 1], "b" + style, label=f"evader ({mode})")
            ax.plot(*path[-1, :, :2].T, "ko", ms=4)
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        ax.set_title(f"{labels[0]} vs {labels[1]}: " + "; ".join(f"{m}: {o}" for _, _, m, o in games), fontsize=8)
        figures.save(fig, out / "paths.png")
        print(f"wrote {out / 'paths.png'}, {out / 'trajectory.npz'}, {out / 'play.json'}")
    if args.video:
        from .envs.render import write_chase_video
        written, count = write_chase_video(args.video, [(p, c, m) for p, c, m, _ in games], labels=labels,
                                           game=config.game, **video)
        print(f"wrote {written} ({count} frames{', kinematic left, physics right' if len(games) > 1 else ''})")
    return 0


def cmd_bench(args) -> int:
    from .envs import gl
    try:
        gl.configure("auto")
    except gl.RenderingUnavailable:
        pass                                # bench reports rendering as not measured
    from .study.bench import run_bench
    run_bench(_config(args, args.scale), quiet=args.quiet)
    return 0


def cmd_compare(args) -> int:
    from .study.compare import run
    from .core.config import preset
    preset(args.scale)                                    # validates the scale before any work
    results = run(Path(args.out), seeds=args.seeds, scale=args.scale, workers=args.jobs, horizon_s=args.horizon,
                  overrides=dict(args.overrides), quiet=args.quiet, log=(lambda *a: None) if args.quiet else print,
                  resume=args.resume)
    from .study.compare_plots import reading
    print(f"compare ({args.seeds} seeds, {args.scale}): " + " ".join(line.lstrip("- ") for line in reading(results)[:2])
          + f" Report: {Path(args.out) / 'report.md'}")
    return 0


def cmd_sweep(args) -> int:
    from .study import sweep
    from .study.compare import LEARNED
    from .core.config import MODES, preset
    preset(args.scale)
    techniques = sweep.parse_list("--techniques", args.techniques, LEARNED)
    modes = sweep.parse_list("--modes", args.modes, MODES)
    sweep.run(Path(args.out), seeds=args.seeds, techniques=techniques, modes=modes, backend=args.backend,
              address=args.address, scale=args.scale, workers=args.jobs, horizon_s=args.horizon,
              overrides=dict(args.overrides), quiet=args.quiet, resume=args.resume,
              log=(lambda *a: None) if args.quiet else print)
    print(f"sweep ({args.backend}, {args.seeds} seeds, {', '.join(techniques)} in {', '.join(modes)}): "
          f"results in {Path(args.out) / 'results.json'}, report {Path(args.out) / 'report.md'}")
    return 0


COMMANDS = {"reproduce": cmd_reproduce, "play": cmd_play, "bench": cmd_bench, "compare": cmd_compare, "sweep": cmd_sweep}


def main(argv: list[str] | None = None) -> int:
    from .core.config import ConfigError
    from .control.policy_files import PolicyFileError
    from .core.files import CorruptFileError
    parser = build_parser()
    args = parser.parse_args(argv)
    warnings.simplefilter("default")
    try:
        return COMMANDS[args.command](args)
    except (ConfigError, PolicyFileError, CorruptFileError, FileNotFoundError, ValueError, RuntimeError) as error:
        print(f"pe-mujoco {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"pe-mujoco {args.command}: interrupted; finished files are kept in the output folder", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
