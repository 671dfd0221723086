"""One run owns its output folder: a lock while it runs, fingerprints to resume by, and earlier
outputs moved aside (never deleted) before a fresh run.

Lock. `owned(out, command)` holds `out/.pe-mujoco.lock` for the whole run: an exclusive
`flock` on the file, which also names the pid, host, command and start time. A second run into
the same folder while the first runs is refused with an :class:`OutputFolderError` naming the
holder. A lock left by a run that died (SIGKILL, power cut) is not held by anyone: the next run
takes it over and says so on stderr. Where the filesystem has no `flock` (some network
filesystems), the pid in the file decides: alive on this host means busy.

Fingerprints. :func:`config_fingerprint` hashes a RunConfig without `physics.threads` (the thread
count never changes results). Checkpoints (see :mod:`pe_mujoco.study.pipeline.driver`) and the results of
compare's jobs (see :mod:`pe_mujoco.study.runs.jobs`) carry one; `--resume` refuses any that does not
match, and a resume whose flags differ from the saved configuration is refused naming the flags.

The door. Every subcommand that writes a folder (reproduce, reproduce --seeds, compare/sweep,
regimes, models, play) enters it through :func:`door`, after every argument has been validated:
the lock; with --resume, a check that the folder holds an earlier run of the same subcommand
(:func:`check_resume`: another subcommand's folder, or one with nothing to resume, is refused in
one line, before anything is created); the move-aside of a fresh run; and the marker
`out/pe-mujoco.json` naming the subcommand and its settings (:func:`folder_kind` also recognises
folders of earlier releases by the file only one subcommand writes).

A rerun without --resume: the earlier outputs are MOVED ASIDE into `out/previous-<UTC time>/`:
every file and folder any pe-mujoco subcommand writes (ALL_OUTPUTS, from each subcommand's
list in OUTPUTS), whichever subcommand wrote them, so one folder holds one run's results;
anything else in the folder is left alone. Nothing is deleted; remove the previous-* folders
yourself when you no longer need them. So an interrupted fresh run never leaves an old,
complete-looking results.json beside its new config.json, and `regimes` run into a `reproduce`
folder never overwrites its results.
"""
from __future__ import annotations

import dataclasses
import json
import os
import socket
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

from ...core import files as storage
from ...core.config import ConfigError, RunConfig
from ...core.errors import UserError
from .checkpoint import fingerprint, without_default_team_fields

LOCK_NAME = ".pe-mujoco.lock"
PREVIOUS_PREFIX = "previous-"
REPRODUCE_OUTPUTS = ("config.json", "results.json", "report.md", "tables.md", "figures", "policies", "history",
                     "trajectories.npz", "checkpoint", "qlbgfc_*.mp4", "heldout.json")
COMPARE_OUTPUTS = ("study.json", "results.json", "report.md", "paths.npz", "figures", "jobs")
SEEDS_OUTPUTS = ("seeds.json", "summary.json", "summary.md", "seed_*", "jobs")
REGIMES_OUTPUTS = ("results.json", "report.md", "figures", "policies", "jobs")
MODELS_OUTPUTS = ("results.json", "table.md")
PLAY_OUTPUTS = ("play.json", "trajectory.npz", "paths.png")
TEAMS_OUTPUTS = ("study.json", "results.json", "report.md", "figures", "jobs", "paths.npz")
MARKER_NAME = "pe-mujoco.json"            # which subcommand wrote the folder, and under which settings
OUTPUTS = {"reproduce": REPRODUCE_OUTPUTS, "reproduce --seeds": SEEDS_OUTPUTS, "compare": COMPARE_OUTPUTS,
           "regimes": REGIMES_OUTPUTS, "models": MODELS_OUTPUTS, "play": PLAY_OUTPUTS, "teams": TEAMS_OUTPUTS}
# a fresh run moves aside what ANY subcommand writes (one folder holds one run's results)
ALL_OUTPUTS = tuple(dict.fromkeys([MARKER_NAME, *(name for names in OUTPUTS.values() for name in names)]))
# folders written before the marker existed: the file that tells which subcommand wrote them, in order
_SIGNATURES = (("seeds.json", "reproduce --seeds"), ("study.json", "compare"), ("config.json", "reproduce"),
               ("play.json", "play"), ("table.md", "models"))


class OutputFolderError(UserError, ValueError):
    """The output folder cannot be used: busy (locked by a running run), a file, or not writable."""


class ResumeMismatch(UserError, ValueError):
    """--resume was asked to continue outputs made under another configuration, or by another subcommand."""


class NothingToResume(UserError, FileNotFoundError):
    """--resume was asked to continue a folder that holds no earlier run."""


# --- the output folder ------------------------------------------------------------------------------
def check_folder(out, flag: str = "--out") -> Path:
    """`out` is a folder this process can write in, or can be created: else OutputFolderError.
    Creates nothing."""
    if out is None or not str(out).strip():
        raise OutputFolderError(f"{flag} is empty: name a folder (for example {flag} runs/mine)")
    out = Path(out)
    if out.is_symlink() and not out.exists():
        raise OutputFolderError(f"{flag} {out} is a symbolic link to nothing (dangling, or a loop): remove it or "
                                f"choose another {flag}")
    if out.exists() and not out.is_dir():
        raise OutputFolderError(f"{flag} {out} is a file, not a folder")
    if out.is_dir():
        try:                                        # a real probe: access() can be wrong for root
            handle, probe = tempfile.mkstemp(dir=out, prefix=".pe-mujoco-probe.")
        except OSError as error:
            raise OutputFolderError(f"{flag} {out} is not writable ({error.strerror})") from None
        os.close(handle)
        os.unlink(probe)
        return out
    parent = out.parent
    while not parent.exists():
        if parent.is_symlink():
            raise OutputFolderError(f"{flag} {out} cannot be created: {parent} is a symbolic link to nothing "
                                    "(dangling, or a loop)")
        parent = parent.parent
    if not parent.is_dir():
        raise OutputFolderError(f"{flag} {out} cannot be created: {parent} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputFolderError(f"{flag} {out} cannot be created: {parent} is not writable")
    return out


def check_file(path, flag: str) -> Path:
    """An output file's path: not a folder, in a folder that exists or can be created and is writable."""
    path = Path(path)
    if path.is_dir():
        raise OutputFolderError(f"{flag} {path} is a folder, not a file")
    if path.is_symlink() and not path.exists():
        raise OutputFolderError(f"{flag} {path} is a symbolic link to nothing (dangling, or a loop): remove it or "
                                f"choose another {flag}")
    check_folder(path.parent if str(path.parent) else Path("."), flag=f"{flag}'s folder")
    return path


# --- the lock ---------------------------------------------------------------------------------------
def _holder_text(holder: dict | None) -> str:
    if not holder:
        return "an unknown process"
    started = holder.get("started")
    when = time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime(started)) if isinstance(started, (int, float)) else "?"
    return f"pid {holder.get('pid')} on {holder.get('host')}, `{holder.get('command')}` since {when}"


def _read_holder(fd: int) -> dict | None:
    try:
        os.lseek(fd, 0, os.SEEK_SET)
        data = json.loads(os.read(fd, 65536).decode() or "null")
        return data if isinstance(data, dict) else None
    except (OSError, ValueError, UnicodeDecodeError):
        return None


def _alive(pid) -> bool:
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _acquire(path: Path) -> tuple[int, dict | None]:
    """(fd of the held lock file, the previous holder's record or None)."""
    for _ in range(100):
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            import fcntl
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            flocked = True
        except BlockingIOError:
            holder = _read_holder(fd)
            os.close(fd)
            raise OutputFolderError(f"{path.parent} is in use by another run ({_holder_text(holder)}); wait for it "
                                    f"to finish or choose another --out") from None
        except (ImportError, OSError):             # no flock here (ENOLCK, ENOSYS...): the pid decides
            flocked = False
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if not same:                                # released (and unlinked) under us: try again
            os.close(fd)
            continue
        holder = _read_holder(fd)
        if not flocked and holder and holder.get("host") == socket.gethostname() and holder.get("pid") != os.getpid() \
                and _alive(holder.get("pid")):
            os.close(fd)
            raise OutputFolderError(f"{path.parent} is in use by another run ({_holder_text(holder)}); wait for it "
                                    f"to finish or choose another --out")
        return fd, holder
    raise OutputFolderError(f"cannot take the lock {path}: it keeps changing")


@contextmanager
def owned(out, command: str):
    """Hold `out`'s lock for the duration (creating `out`); see the module doc."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / LOCK_NAME
    fd, holder = _acquire(path)
    try:
        if holder:
            print(f"pe-mujoco: note: taking over the lock left in {out} by a run that is no longer running "
                  f"({_holder_text(holder)})", file=sys.stderr)
        record = {"pid": os.getpid(), "host": socket.gethostname(), "command": command, "started": time.time()}
        os.ftruncate(fd, 0)
        os.lseek(fd, 0, os.SEEK_SET)
        os.write(fd, json.dumps(record).encode())
        yield out
    finally:
        try:
            os.unlink(path)                         # while still holding it; a waiter re-checks the inode
        except FileNotFoundError:
            pass
        os.close(fd)


# --- moving earlier outputs aside ------------------------------------------------------------------
def move_aside(out, names, log=None) -> Path | None:
    """Move the entries of `out` matching `names` (glob patterns) into out/previous-<UTC time>/;
    returns that folder, or None when there was nothing to move."""
    out = Path(out)
    found = sorted({p for pattern in names for p in out.glob(pattern)
                    if p.name != LOCK_NAME and not p.name.startswith(PREVIOUS_PREFIX)})
    if not found:
        return None
    stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
    target, n = out / f"{PREVIOUS_PREFIX}{stamp}", 1
    while target.exists():
        n += 1
        target = out / f"{PREVIOUS_PREFIX}{stamp}-{n}"
    target.mkdir()
    for path in found:
        os.rename(path, target / path.name)
    if log is not None:
        log(f"moved the earlier outputs in {out} aside into {target} (pass --resume to continue them instead)")
    return target


# --- the door: every subcommand that writes a folder goes through it ---------------------------------
def folder_kind(out) -> str | None:
    """The subcommand whose outputs `out` holds (its marker, else the file that only it writes), or None."""
    out = Path(out)
    marker = out / MARKER_NAME
    if marker.is_file():
        try:
            data = json.loads(marker.read_text())
        except (OSError, ValueError, UnicodeDecodeError):
            data = None
        if isinstance(data, dict) and data.get("command") in OUTPUTS:
            return data["command"]
        raise OutputFolderError(f"{marker} is not a pe-mujoco marker (it should name the subcommand that wrote "
                                f"{out}); move it away, or choose another --out")
    for name, kind in _SIGNATURES:
        if (out / name).is_file():
            return kind
    results = out / "results.json"
    if results.is_file():
        try:
            data = json.loads(results.read_text())
        except (OSError, ValueError, UnicodeDecodeError):
            data = None
        if isinstance(data, dict) and "grid" in data:
            return "regimes"
    if (out / "jobs").is_dir() and any((out / "jobs").glob("point_*")):
        return "regimes"
    return None


def check_resume(out, command: str) -> None:
    """--resume may continue `out`: it holds an earlier run of `command` (else one line naming what it holds)."""
    out = Path(out)
    kind = folder_kind(out) if out.is_dir() else None
    if kind is None:
        signature = next((name for name, of in _SIGNATURES if of == command), "results.json")
        raise NothingToResume(f"--resume: nothing to resume in {out} (no earlier `pe-mujoco {command}` run there: no "
                              f"{MARKER_NAME} nor {signature}); drop --resume to start one")
    if kind != command:
        raise ResumeMismatch(f"--resume: {out} holds the outputs of `pe-mujoco {kind}`, not of `pe-mujoco {command}`; "
                             f"resume it with `pe-mujoco {kind} --resume`, or choose another --out")


@contextmanager
def door(out, command: str, *, settings=None, resume: bool | None = False, log=None):
    """The one way into an output folder, for every subcommand that writes one (see the module doc).

    Validate everything else BEFORE entering. Then: `out` is checked (writable, creatable); with
    resume=True it must hold an earlier run of `command` (:func:`check_resume`, before anything is
    created); the lock is taken for the duration; a fresh run (resume=False, or resume=None and the
    folder holds another subcommand's outputs) moves every earlier pe-mujoco output aside into
    out/previous-<UTC time>/; resume=None (the studies' API default) otherwise continues what is
    there (a run of the same subcommand, or job files of no known run);
    and the marker (out/pe-mujoco.json: the subcommand and its settings) is written."""
    out = check_folder(out)
    if resume:
        check_resume(out, command)
    with owned(out, command):
        kind = folder_kind(out)
        if resume:
            check_resume(out, command)                  # again, under the lock
        continuing = bool(resume) or (resume is None and kind in (None, command))   # None: unless another's
        if not continuing:
            move_aside(out, ALL_OUTPUTS, log)
        if not continuing or not (out / MARKER_NAME).is_file():
            from ...core.files import jsonable, write_json
            write_json(out / MARKER_NAME, {"command": command, "settings": jsonable(settings),
                                           "started": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())})
        yield out


# --- configurations and fingerprints -------------------------------------------------------------------
def config_fingerprint(config: RunConfig) -> str:
    """A hash of everything in `config` that can change results (all but physics.threads)."""
    data = config.to_dict()
    data["physics"] = {k: v for k, v in data["physics"].items() if k != "threads"}
    return fingerprint(data)


def config_differences(saved: RunConfig, config: RunConfig) -> list[str]:
    """The dotted names whose values differ between two configurations (physics.threads aside)."""
    def flat(data, prefix=""):
        items = {}
        for key, value in data.items():
            if isinstance(value, dict):
                items.update(flat(value, f"{prefix}{key}."))
            else:
                items[f"{prefix}{key}"] = value
        return items
    from ...core.files import jsonable
    a, b = (flat(without_default_team_fields(jsonable(c.to_dict()))) for c in (saved, config))
    return sorted(k for k in set(a) | set(b) if k != "physics.threads" and a.get(k) != b.get(k))


def load_run_config(path) -> RunConfig:
    """A run's saved config.json, every key checked: ConfigError naming the file and the key."""
    from ...core.files import read_json
    from .validation import check_value
    path = Path(path)
    data = read_json(path)
    if not isinstance(data, dict):
        raise ConfigError(f"{path} must hold a JSON object, got {type(data).__name__}")
    template = RunConfig().to_dict()
    sections = {f.name for f in dataclasses.fields(RunConfig) if isinstance(template[f.name], dict)}
    for key, value in data.items():
        if key not in template:
            raise ConfigError(f"{path}: unknown key {key!r}; allowed: {sorted(template)}")
        if key in sections:
            if not isinstance(value, dict):
                raise ConfigError(f"{path}: {key} must be an object of parameters, got {type(value).__name__}")
            for name, item in value.items():
                if name not in template[key]:
                    raise ConfigError(f"{path}: unknown key {key}.{name}; allowed: {sorted(template[key])}")
                check_value(f"{path}: {key}.{name}", template[key][name], item)
        else:
            check_value(f"{path}: {key}", template[key], value)
    for key in sections - {"physics"}:
        if key not in data:
            raise ConfigError(f"{path}: missing section {key!r}")
    try:
        return RunConfig.from_dict(data)
    except ConfigError as error:
        raise ConfigError(f"{path}: {error}") from None
    except (TypeError, KeyError, ValueError, AttributeError) as error:
        raise ConfigError(f"{path} is not a valid run configuration: {type(error).__name__}: {error}") from None


def resume_conflicts(saved: RunConfig, given: dict) -> list[str]:
    """The flags in `given` ({"--seed": 3, "--set": {key: value}, ...}) that would change `saved`."""
    from ...core.config import with_overrides
    conflicts = []
    for flag, attribute in (("--seed", "seed"), ("--mode", "mode"), ("--scale", "scale")):
        if flag in given and given[flag] != getattr(saved, attribute):
            conflicts.append(f"{flag} {given[flag]} (the run has {getattr(saved, attribute)})")
    overrides = {key: value for key, value in (given.get("--set") or {}).items() if key != "physics.threads"}
    if not overrides:
        return conflicts
    # all at once: physics.preset resets the physics options the other --set values then change
    differences = config_differences(saved, with_overrides(saved, overrides))

    def shown(key, value):
        return f"--set {key}={json.dumps(value) if not isinstance(value, str) else value}"
    named = [key for key in overrides if key in differences]
    for key in named:                                   # a parameter the run has another value of
        section, _, name = key.partition(".")
        old = getattr(getattr(saved, section), name) if name else getattr(saved, key)
        conflicts.append(f"{shown(key, overrides[key])} (the run has {old!r})")
    others = [d for d in differences if d not in named]  # changed through physics.preset
    if others:
        conflicts.append(f"{shown('physics.preset', overrides.get('physics.preset'))} (it changes "
                         f"{', '.join(others)} of the run)")
    return conflicts


def check_saved_settings(path: Path, settings: dict, flags: dict[str, str], *, what: str) -> None:
    """--resume: the settings saved in `path` (when it exists) equal `settings` on every key of `flags`
    {key: the option that sets it}, else ResumeMismatch naming each option that differs."""
    if not path.is_file():
        return
    saved = storage.read_json(path)
    if not isinstance(saved, dict):
        raise storage.CorruptFileError(f"{path} is not a {what} description")
    new = storage.jsonable(settings)
    differing = [f"{flag} {_shown(new[key])} (the {what} has {_shown(saved.get(key))})"
                 for key, flag in flags.items() if saved.get(key) != new[key]]
    if differing:
        raise ResumeMismatch(f"--resume continues the {what} in {path.parent} with its own settings, and these flags "
                             f"differ from them: {'; '.join(differing)}. Drop them, or start over without "
                             "--resume (the earlier outputs are moved aside)")


def _shown(value) -> str:
    if isinstance(value, list):
        return ",".join(str(v) for v in value)
    if isinstance(value, dict):
        return " ".join(f"{k}={v}" for k, v in value.items()) or "(none)"
    return str(value)


__all__ = ["ALL_OUTPUTS", "COMPARE_OUTPUTS", "LOCK_NAME", "MARKER_NAME", "NothingToResume", "OUTPUTS", "OutputFolderError",
           "REPRODUCE_OUTPUTS", "ResumeMismatch", "check_file", "check_folder", "check_resume", "check_saved_settings",
           "config_differences", "config_fingerprint", "door", "folder_kind", "load_run_config", "move_aside", "owned",
           "resume_conflicts"]
