"""Checkpoints of a long run: arrays, metadata and the random generator's state in one file.

Each checkpoint is `<folder>/<name>.npz`, written atomically, holding its arrays and a JSON
metadata entry (with the numpy Generator's bit-generator state). Loading one restores the
generator, so a resumed run draws the same numbers an uninterrupted one would have drawn.

A checkpoint may carry a `fingerprint` of the configuration it was made under (see
:func:`fingerprint`); loading it with another fingerprint is a :class:`CheckpointMismatch`.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from ...core.config import GameConfig, QLambdaConfig
from ...core.errors import UserError
from ...core.files import CorruptFileError, jsonable, read_npz, write_npz

META = "__meta__"


class CheckpointMismatch(UserError, ValueError):
    """A checkpoint was made under another configuration than the run that tries to continue it."""


def fingerprint(data) -> str:
    """A short stable hash of JSON-able data (e.g. the configuration sections a stage depends on).
    A game's team fields at their defaults (a 1v1 game) are left out, so that a 1v1 configuration
    hashes as it did before teams were a parameter, and earlier runs resume."""
    text = json.dumps(without_default_team_fields(jsonable(data)), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


_TEAM_DEFAULTS = {name: jsonable(getattr(GameConfig(), name)) for name in GameConfig.TEAM_FIELDS}
_SHARING_DEFAULT = QLambdaConfig().sharing


def without_default_team_fields(data):
    """`data` without the team fields of any game in it that are at their defaults (a 1v1 game's),
    nor a Q(lambda) section's table sharing at its default."""
    if isinstance(data, dict):
        game = "pursuers" in data and "evader_speed" in data             # a GameConfig's fields
        qlambda = "trace_decay" in data and "sharing" in data              # a QLambdaConfig's
        return {key: without_default_team_fields(value) for key, value in data.items()
                if not (game and key in _TEAM_DEFAULTS and value == _TEAM_DEFAULTS[key])
                and not (qlambda and key == "sharing" and value == _SHARING_DEFAULT)}
    if isinstance(data, list):
        return [without_default_team_fields(value) for value in data]
    return data


class Checkpoint:
    def __init__(self, folder: Path):
        self.folder = Path(folder)

    def path(self, name: str) -> Path:
        return self.folder / f"{name}.npz"

    def has(self, name: str) -> bool:
        return self.path(name).is_file()

    def save(self, name: str, rng: np.random.Generator, arrays: dict | None = None, **meta) -> None:
        meta = dict(meta, rng=rng.bit_generator.state)
        write_npz(self.path(name), **{META: np.array(json.dumps(meta))}, **(arrays or {}))

    def load(self, name: str, rng: np.random.Generator, *, expect: str | None = None) -> tuple[dict, dict]:
        """(arrays, metadata) of a checkpoint; `rng` continues from the saved state. With `expect`,
        the checkpoint's fingerprint must be that one (else CheckpointMismatch, rng untouched)."""
        data = read_npz(self.path(name))
        if META not in data:
            raise CorruptFileError(f"{self.path(name)} is not a pe-mujoco checkpoint")
        meta = json.loads(str(data.pop(META)))
        if expect is not None:
            found = meta.pop("fingerprint", None)
            if found != expect:
                raise CheckpointMismatch(f"{self.path(name)} was made under another configuration (fingerprint "
                                         f"{found!r}, this run {expect!r}); start over without --resume, or resume "
                                         "with the configuration it was made under")
        state = meta.pop("rng")
        if state.get("bit_generator") != type(rng.bit_generator).__name__:
            raise CorruptFileError(f"{self.path(name)} holds a {state.get('bit_generator')} state, not {type(rng.bit_generator).__name__}")
        rng.bit_generator.state = state
        return data, meta

    def discard(self, names) -> None:
        for name in names:
            self.path(name).unlink(missing_ok=True)
