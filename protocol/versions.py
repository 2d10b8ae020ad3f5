"""Versions of Python and of installed distributions, for the records that say what
produced a result (maps, sessions, benchmarks). Reads package metadata only: nothing
here imports the packages it names."""

from __future__ import annotations

import platform
from functools import cache
from importlib import metadata


def software_versions(distributions: tuple[str, ...]) -> dict[str, str]:
    """{"python": version, distribution: version, ...} for each of `distributions` that is
    installed (one that is not is left out); a new dict each call."""
    return dict(_versions(distributions))


@cache
def _versions(distributions: tuple[str, ...]) -> tuple[tuple[str, str], ...]:
    """Read once per process: parsing package metadata takes milliseconds, and a training
    records its versions at every refinement."""
    versions = [("python", platform.python_version())]
    for dist in distributions:
        try:
            versions.append((dist, metadata.version(dist)))
        except metadata.PackageNotFoundError:
            continue
    return tuple(versions)
