"""An evaluation plan: which `g2p` experiments to run, on which seeds and simulated rigs,
read from a TOML file (docs/evaluation.md shows the format; docs/results/plan.toml is the
pinned one).

    [[entry]]                       one experiment on a range of seeds
    name = "treadmill/default"      its results' folder under the evaluation folder
    command = ["treadmill"]         the g2p command (["air", "single"], ["perturb"], ...)
    seeds = { first = 3001, count = 15 }
    args = ["--no-refine"]          options of that command (optional)
    rig = { belt_friction_n = 0.55 }   parameters of the simulated rig (optional)

    [[grid]]                        the same experiment in every cell of a grid of rigs
    name = "grid"                   cells are named <name>/<arm>/<axis><factor>-...
    command = ["treadmill"]
    seeds = { first = 3601, count = 5 }
    arms = { default = [], no-refine = ["--no-refine"] }
    [[grid.axis]]
    label = "friction"              a factor on each base value, all of an axis's at once
    factors = [0.7, 1.0, 1.3]
    base = { belt_friction_n = 0.55 }

Every job (an entry's or a cell's command on one seed) is a session of its own, a pure
function of the command, its options, the rig and the seed. A mistake in the file is one
PlanError naming the entry and the field.
"""

from __future__ import annotations

import itertools
import re
import tomllib
from dataclasses import dataclass
from functools import cache
from pathlib import Path
from typing import Any

from host_learner.errors import ConfigError

#: The g2p commands an entry may run: each takes --seed, --session, --quiet and --json.
COMMANDS = (("treadmill",), ("air", "single"), ("air", "generalize"), ("air", "track"),
            ("air", "coverage"), ("perturb",))
#: Options the runner sets itself, refused in an entry's args.
RUNNER_OPTIONS = ("--pi", "--keys", "--pi-key", "--insecure", "--seed", "--session", "--resume",
                  "--json", "--quiet", "--yes", "--view", "--babble-session", "--allow-changed")
NAME = re.compile(r"^[a-z0-9][a-z0-9._-]*(/[a-z0-9][a-z0-9._-]*)*$")
MAX_SEEDS = 1000


class PlanError(ConfigError):
    """An evaluation plan that cannot be run as written."""


@dataclass(frozen=True)
class Job:
    """One session of the evaluation."""

    entry: str  #: the entry's (or grid cell's) name, a relative folder
    command: tuple[str, ...]
    seed: int
    args: tuple[str, ...]
    rig: tuple[tuple[str, str], ...]  #: simulated rig parameters, KEY → VALUE text, sorted
    grid: str = ""  #: the [[grid]] the job is a cell of ("" for an [[entry]]'s)

    @property
    def name(self) -> str:
        """The job's folder under the evaluation folder: `<entry>/seed-NNNN`."""
        return f"{self.entry}/seed-{self.seed:04d}"

    def to_dict(self) -> dict[str, Any]:
        return {"entry": self.entry, "command": list(self.command), "seed": self.seed,
                "args": list(self.args), "rig": dict(self.rig)}


@dataclass(frozen=True)
class Plan:
    """The jobs of a plan file, in the file's order (an entry's seeds in turn)."""

    jobs: tuple[Job, ...]
    text: str  #: the file as read (recorded with the results)

    @property
    def entries(self) -> list[str]:
        return list(dict.fromkeys(job.entry for job in self.jobs))

    def only(self, patterns: list[str]) -> list[Job]:
        """The jobs whose entry matches one of the shell-style `patterns` (all if none)."""
        from fnmatch import fnmatchcase

        if not patterns:
            return list(self.jobs)
        for pattern in patterns:
            if not any(fnmatchcase(entry, pattern) for entry in self.entries):
                more = ", …" if len(self.entries) > 6 else ""
                raise PlanError(f"--only {pattern}: no entry of the plan matches it "
                                f"(entries: {', '.join(self.entries[:6])}{more})")
        return [job for job in self.jobs if any(fnmatchcase(job.entry, p) for p in patterns)]


def read_plan(path: Path) -> Plan:
    """The plan in `path`; a PlanError for a missing or malformed file or a bad field."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise PlanError(f"{path} does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise PlanError(f"{path}: cannot be read ({exc})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise PlanError(f"{path}: not TOML ({exc})") from None
    unknown = sorted(set(data) - {"evaluation", "entry", "grid"})
    if unknown:
        raise PlanError(f"{path}: unknown table {unknown[0]!r} (a plan has [evaluation], "
                        "[[entry]] and [[grid]])")
    jobs: list[Job] = []
    for i, entry in enumerate(_tables(data, "entry", path)):
        where = f"{path}: entry {i + 1}"
        _fields(entry, {"name", "command", "seeds", "args", "rig"}, where)
        name = _name(entry, where)
        command, seeds = _command(entry, where), _seeds(entry, where)
        args = _args(entry, where, command)
        rig = _rig(entry.get("rig", {}), f"{where} ({name}): rig")
        jobs += [Job(name, command, seed, args, rig) for seed in seeds]
    for i, grid in enumerate(_tables(data, "grid", path)):
        where = f"{path}: grid {i + 1}"
        _fields(grid, {"name", "command", "seeds", "arms", "axis"}, where)
        jobs += _grid_jobs(grid, where)
    if not jobs:
        raise PlanError(f"{path}: the plan has no [[entry]] or [[grid]]")
    seen: set[str] = set()
    for job in jobs:
        if job.name in seen:
            raise PlanError(f"{path}: two jobs share the folder {job.name} (entry names must differ)")
        seen.add(job.name)
    entries = {job.entry for job in jobs}
    nested = next((e for e in sorted(entries) if any(other.startswith(e + "/") for other in entries)), None)
    if nested is not None:
        raise PlanError(f"{path}: the entry {nested} would hold another entry's folder (names must "
                        "not be a folder of another entry)")
    return Plan(tuple(jobs), text)


def _grid_jobs(grid: dict[str, Any], where: str) -> list[Job]:
    name = _name(grid, where)
    command, seeds = _command(grid, where), _seeds(grid, where)
    arms = grid.get("arms")
    if not isinstance(arms, dict) or not arms:
        raise PlanError(f"{where} ({name}): arms must be a table of arm name → options")
    axes = grid.get("axis")
    if not isinstance(axes, list) or not axes:
        raise PlanError(f"{where} ({name}): needs at least one [[grid.axis]]")
    levels: list[list[tuple[str, dict[str, str]]]] = []
    seen: set[str] = set()
    for k, axis in enumerate(axes):
        at = f"{where} ({name}) axis {k + 1}"
        if not isinstance(axis, dict):
            raise PlanError(f"{at}: must be a table")
        _fields(axis, {"label", "factors", "base"}, at)
        label = axis.get("label")
        if not isinstance(label, str) or not re.fullmatch(r"[a-z][a-z0-9_]*", label):
            raise PlanError(f"{at}: label must be a lower-case word, got {label!r}")
        factors = axis.get("factors")
        if not isinstance(factors, list) or not factors or not all(
                isinstance(f, int | float) and not isinstance(f, bool) and f > 0 for f in factors):
            raise PlanError(f"{at} ({label}): factors must be a list of positive numbers")
        base = axis.get("base")
        if not isinstance(base, dict) or not base or not all(
                isinstance(v, int | float) and not isinstance(v, bool) for v in base.values()):
            raise PlanError(f"{at} ({label}): base must be a table of rig parameter → number")
        twice = sorted(seen & set(base))
        if twice:
            raise PlanError(f"{at} ({label}): {twice[0]} is already set by another axis")
        seen |= set(base)
        levels.append([(f"{label}{f:g}", {key: _number(value * f) for key, value in base.items()})
                       for f in factors])
    jobs: list[Job] = []
    for arm, options in arms.items():
        arm_args = _args({"args": options}, f"{where} ({name}) arm {arm}", command)
        for cell in itertools.product(*levels):
            params: dict[str, str] = {}
            for _, values in cell:
                params.update(values)
            entry = f"{name}/{arm}/{'-'.join(label for label, _ in cell)}"
            if not NAME.match(entry):
                raise PlanError(f"{where}: arm {arm!r} makes the folder name {entry!r}, "
                                "which is not lower-case letters, digits, '.', '_' and '-'")
            jobs += [Job(entry, command, seed, arm_args, tuple(sorted(params.items())), name)
                     for seed in seeds]
    return jobs


def _number(value: float) -> str:
    """A rig value as the daemon reads it: 12 significant digits, enough for any value a
    plan writes, while the float noise of a product (0.55 × 0.7 = 0.38499999999999995)
    reads as the number meant (0.385)."""
    return f"{value:.12g}"


def _tables(data: dict[str, Any], key: str, path: Path) -> list[dict[str, Any]]:
    tables = data.get(key, [])
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise PlanError(f"{path}: {key} must be an array of tables ([[{key}]])")
    return tables


def _fields(table: dict[str, Any], allowed: set[str], where: str) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise PlanError(f"{where}: unknown field {unknown[0]!r} (fields: {', '.join(sorted(allowed))})")


def _name(table: dict[str, Any], where: str) -> str:
    name = table.get("name")
    if not isinstance(name, str) or not NAME.match(name):
        raise PlanError(f"{where}: name must be lower-case words separated by '/', got {name!r}")
    return name


def _command(table: dict[str, Any], where: str) -> tuple[str, ...]:
    command = table.get("command")
    if not isinstance(command, list) or tuple(command) not in COMMANDS:
        known = ", ".join(" ".join(c) for c in COMMANDS)
        raise PlanError(f"{where} ({table.get('name')}): command must be one of: {known}; "
                        f"got {command!r}")
    return tuple(command)


def _seeds(table: dict[str, Any], where: str) -> range:
    seeds = table.get("seeds")
    first = seeds.get("first") if isinstance(seeds, dict) else None
    count = seeds.get("count") if isinstance(seeds, dict) else None
    if not (isinstance(seeds, dict) and set(seeds) == {"first", "count"}
            and type(first) is int and type(count) is int
            and first >= 0 and 1 <= count <= MAX_SEEDS and first + count <= 2**32):
        raise PlanError(f"{where} ({table.get('name')}): seeds must be {{ first = S, count = N }} "
                        f"with S ≥ 0 and 1 ≤ N ≤ {MAX_SEEDS}, got {seeds!r}")
    return range(first, first + count)


def _args(table: dict[str, Any], where: str, command: tuple[str, ...]) -> tuple[str, ...]:
    args = table.get("args", [])
    if not isinstance(args, list) or not all(isinstance(a, str) for a in args):
        raise PlanError(f"{where}: args must be a list of strings, got {args!r}")
    known = command_options(command)
    for arg in args:
        if not arg.startswith("--") or arg == "--":
            continue
        option = arg.split("=", 1)[0]
        meant = option
        if option not in known:  # argparse reads an unambiguous abbreviation as the option
            matches = sorted(o for o in known if o.startswith(option))
            if len(matches) != 1:
                also = f" (it abbreviates {', '.join(matches)})" if matches else ""
                raise PlanError(f"{where}: {option} is not an option of g2p {' '.join(command)}{also}")
            meant = matches[0]
        if meant in RUNNER_OPTIONS:
            raise PlanError(f"{where}: args must not set {meant} (the runner sets it for every job)")
    return tuple(args)


@cache
def command_options(command: tuple[str, ...]) -> frozenset[str]:
    """The long options of `g2p COMMAND`, read from its parser."""
    import argparse

    from host_learner.cli import build_parser

    parser: argparse.ArgumentParser = build_parser(command[0])
    for word in command:
        sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        parser = sub.choices[word]
    return frozenset(s for a in parser._actions for s in a.option_strings if s.startswith("--"))


def _rig(rig: Any, where: str) -> tuple[tuple[str, str], ...]:
    if not isinstance(rig, dict) or not all(
            isinstance(v, int | float | str) and not isinstance(v, bool) for v in rig.values()):
        raise PlanError(f"{where} must be a table of parameter → number, got {rig!r}")
    return tuple(sorted((key, value if isinstance(value, str) else _number(value))
                        for key, value in rig.items()))
