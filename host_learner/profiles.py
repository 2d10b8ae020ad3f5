"""Settings profiles: named sets of settings applied before the command line's options.

`default` is this project's settings. `authors` applies every choice of the authors'
published code where our defaults depart from it and the code has a setting for it
(docs/departures.md lists each, with the authors' file and line, and those that are not
settings yet). A profile is recorded in the session (`profile` in its settings), and an
option that contradicts the profile is refused, naming both.

A profile is keyed by the name of the settings class it sets (so this module imports none
of them, and they can name the profiles).
"""

from __future__ import annotations

import argparse
from dataclasses import fields, is_dataclass, replace
from typing import Any, TypeVar

from host_learner.errors import ConfigError

T = TypeVar("T")

#: The Task A features of the authors' hardware code (bypython_reinforce_mode_based.m, line
#: 177): 0.85 + a fixed pattern, the same trajectory in every replicate.
AUTHORS_TASK_A_FEATURES = (0.75, 0.95, 1.0, 0.97, 0.85, 0.75, 0.74, 0.95, 0.99, 0.75)

#: profile → settings class name → field → value.
PROFILES: dict[str, dict[str, dict[str, Any]]] = {
    "default": {},
    "authors": {
        # activation and angles paired in the same row; the babble starts with every motor
        # at the minimum tension
        "TreadmillConfig": {"lag_ticks": 0, "babble_start": "lowest"},
        "AirConfig": {"lag_ticks": 0, "babble_start": "lowest"},
        # hip follows sin θ; ~93 % / 86 % of the range; a 4-sample window, in the air too
        "CycleShape": {"direction": "hip_sin", "range_fraction": (0.93, 0.86),
                       "smoothing_window": 4},
        # MATLAB trainlm: its damping, any new best is progress, exact Levenberg–Marquardt
        "MapConfig": {"damping": "trainlm", "min_val_improvement": 0.0, "curvature_samples": None},
        # Task A: their fixed trajectory, one babble and map 0 for every replicate, their error
        "SingleSettings": {"trajectory": "authors", "shared_babble": True, "error": "authors"},
    },
}
PROFILE_NAMES = tuple(PROFILES)


def apply_profile(profile: str, settings: T) -> T:
    """`settings` with the profile's values for its class, and likewise for each nested
    settings object (cycle, search, map)."""
    values = dict(PROFILES[profile].get(type(settings).__name__, {}))
    for f in fields(settings):  # type: ignore[arg-type]
        inner = getattr(settings, f.name)
        if is_dataclass(inner) and not isinstance(inner, type):
            values[f.name] = apply_profile(profile, inner)
    return replace(settings, **values)  # type: ignore[type-var]


def refuse_contradictions(profile: str, cls: type, args: argparse.Namespace,
                          names: tuple[str, ...]) -> None:
    """A ConfigError for the first option of `names` (fields of `cls`) that was given with
    a value other than the one the profile sets."""
    from host_learner.settings import dest_of, flag_of

    fixed = PROFILES[profile].get(cls.__name__, {})
    for name in names:
        if name not in fixed:
            continue
        given = getattr(args, dest_of(cls, name), None)
        if given is None:
            continue
        if (tuple(given) if isinstance(given, list) else given) != fixed[name]:
            raise ConfigError(f"{flag_of(cls, name)} {_words(given)} contradicts --profile "
                              f"{profile}, which sets it to {_words(fixed[name])}")


def _words(value: Any) -> str:
    if isinstance(value, (list, tuple)):
        return " ".join(str(v) for v in value)
    return str(value)


def options_under(profile: str, base: T, args: argparse.Namespace, names: tuple[str, ...],
                  **fixed: Any) -> T:
    """`settings.from_args` for settings `base` that already hold the profile's values: an
    option that contradicts the profile is refused first."""
    from host_learner.settings import from_args

    refuse_contradictions(profile, type(base), args, names)
    return from_args(base, args, names, **fixed)
