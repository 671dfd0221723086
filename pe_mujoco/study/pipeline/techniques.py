"""The four techniques of the paper, written once, and the one key scheme for their results.

A technique is a pair of controllers (pursuer, evader). `classical` is fixed; the three learned
ones are produced by a *trainer*, one run of :func:`pe_mujoco.study.pipeline.driver.train`:

| technique   | label               | produced by the trainer(s)       |
|-------------|---------------------|----------------------------------|
| classical   | classical (optimal) | none: u = sat(delta)             |
| qlambda     | Q(lambda) only      | qlambda (phase 1), or qlbgfc     |
| reward_ga   | reward-based GA     | reward_ga                        |
| qlbgfc      | QLBGFC              | qlbgfc (phase 1, stages 1, 2)    |

QLBGFC's phase 1 *is* the Q(lambda) technique (same random stream, so training `qlambda` alone
gives the very tables of QLBGFC's phase 1), so one `qlbgfc` training yields both.

Keys of results (compare's job files, results.json, reports and figures):

    controller_key("qlbgfc", "physics") == "qlbgfc@physics"   a technique as trained in a mode
    controller_key("classical", ...)    == "classical"        (the classical one is not trained)
    matchup_key("qlbgfc", "classical")  == "qlbgfc_vs_classical"   pursuer of one against evader of another
    evaluated_key("physics", "qlbgfc@kinematic") == "physics/qlbgfc@kinematic"   flat form of
        results[...]["physics"]["qlbgfc@kinematic"], for npz files

The evaluation mode is a level of the JSON (`summary[eval_mode][controller_key]`,
`cross_play[eval_mode][matchup_key]`), never part of a key.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ...core.errors import ConfigError


@dataclass(frozen=True)
class Technique:
    name: str
    label: str                       # for tables and figures
    color: str                       # for figures
    trainers: tuple[str, ...]        # trainers whose result holds this technique's controllers, preferred last
    stream: tuple[int, ...] | None   # random stream of its trainer: default_rng([seed, *stream]); None: not trained


TECHNIQUES: dict[str, Technique] = {t.name: t for t in (
    Technique("classical", "classical (optimal)", "k", (), None),
    Technique("qlambda", "Q(λ) only", "tab:orange", ("qlambda", "qlbgfc"), ()),
    Technique("reward_ga", "reward-based GA", "tab:green", ("reward_ga",), (1,)),
    Technique("qlbgfc", "QLBGFC", "tab:blue", ("qlbgfc",), ()),
)}
NAMES = tuple(TECHNIQUES)                                         # classical, qlambda, reward_ga, qlbgfc
LEARNED = tuple(name for name in NAMES if TECHNIQUES[name].trainers)
TRAINERS = ("qlambda", "qlbgfc", "reward_ga")                     # what driver.train accepts
PROVIDES = {"qlambda": ("qlambda",), "qlbgfc": ("qlambda", "qlbgfc"), "reward_ga": ("reward_ga",)}
LABELS = {name: t.label for name, t in TECHNIQUES.items()}
COLORS = {name: t.color for name, t in TECHNIQUES.items()}
UNTRAINED = "none"                                                # the trained-in mode of classical in tables


def check(names, allowed=NAMES) -> list[str]:
    names = list(names)
    unknown = [name for name in names if name not in allowed]
    if unknown:
        raise ConfigError(f"unknown technique(s) {unknown}; allowed: {list(allowed)}")
    return names


def rng(trainer: str, seed: int) -> np.random.Generator:
    """The trainer's own random stream: qlambda and qlbgfc share default_rng(seed) (QLBGFC's phase 1
    is the Q(lambda) technique), the reward-based GA draws from default_rng([seed, 1])."""
    stream = TECHNIQUES[trainer].stream
    return np.random.default_rng([seed, *stream] if stream else seed)


def trainers_for(techniques) -> list[str]:
    """The fewest trainers whose results hold every learned technique in `techniques`, in table order:
    qlbgfc covers qlambda when both are asked for."""
    wanted = [t for t in check(techniques) if TECHNIQUES[t].trainers]
    chosen = []
    for technique in wanted:
        if not any(technique in PROVIDES[trainer] for trainer in chosen):
            options = TECHNIQUES[technique].trainers
            best = next((t for t in reversed(options) if t in wanted), options[0])
            chosen.append(best)
    return sorted(dict.fromkeys(chosen), key=TRAINERS.index)


def trainer_of(technique: str, techniques) -> str:
    """Which of trainers_for(techniques) produced `technique`."""
    for trainer in trainers_for(techniques):
        if technique in PROVIDES[trainer]:
            return trainer
    raise ValueError(f"{technique!r} is not trained among {list(techniques)}")


def controller_key(technique: str, trained_in: str | None = None) -> str:
    if TECHNIQUES[technique].trainers:
        if trained_in is None:
            raise ValueError(f"{technique} needs the mode it was trained in")
        return f"{technique}@{trained_in}"
    return technique


def parse_controller_key(key: str) -> tuple[str, str | None]:
    """(technique, trained-in mode or None for classical)."""
    technique, _, trained_in = key.partition("@")
    return technique, (trained_in or None)


def matchup_key(pursuer: str, evader: str) -> str:
    return f"{pursuer}_vs_{evader}"


def parse_matchup_key(key: str) -> tuple[str, str]:
    pursuer, sep, evader = key.partition("_vs_")
    if not sep:
        raise ValueError(f"not a matchup key: {key!r}")
    return pursuer, evader


def evaluated_key(eval_mode: str, key: str) -> str:
    return f"{eval_mode}/{key}"


def plays_key(key: str) -> str:
    """The npz entry holding each game's number of plays beside a trajectory entry `key`."""
    return f"{key}.plays"


def qlbgfc_wall_s(times: dict) -> float:
    """QLBGFC's wall time from its learning_time_s: phase1 + stage1 + stage1_validation + stage2 (a
    record without the validation choice, from before it was timed apart, counts it as 0)."""
    return times["phase1"] + times["stage1"] + times.get("stage1_validation", 0.0) + times["stage2"]


__all__ = ["COLORS", "LABELS", "LEARNED", "NAMES", "PROVIDES", "TECHNIQUES", "TRAINERS", "Technique", "check",
           "controller_key", "evaluated_key", "matchup_key", "parse_controller_key", "parse_matchup_key", "plays_key",
           "qlbgfc_wall_s", "rng", "trainer_of", "trainers_for"]
