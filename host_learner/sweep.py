"""A sweep: N independent treadmill sessions, each a pure function of (settings, seed), each
against its own simulated daemon, in its own session folder under the sweep folder.

    <sweep>/sweep.json            what the sweep is: experiment, first seed, runs, settings, rig
    <sweep>/summary.json          kind "sweep": the statistics and every run's summary
    <sweep>/runs/seed-NNNN/       one session per run (docs/sessions.md)

Run k (0-based) has seed S + k and session name seed-<S + k>. Running the same command
again resumes: finished runs are kept, unfinished ones continue from their session. A
sweep folder refuses other settings, naming the keys that differ.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from host_learner.errors import LearnerError
from host_learner.report.stats import sweep_statistics
from host_learner.session import read_json
from host_learner.settings import differing_keys
from host_learner.treadmill_config import TreadmillConfig
from protocol.cli_args import typed_value
from protocol.files import write_atomic

SWEEP_FORMAT = 1
SWEEP_NAME = "sweep.json"


class SweepError(LearnerError):
    """A sweep folder that cannot be used as asked (other settings, not a sweep, ...)."""


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: everything a worker needs (picklable, no open resources)."""

    index: int  #: 0-based position in the sweep
    seed: int  #: the session seed
    session_dir: str  #: the run's session folder (absolute)
    settings: dict[str, Any]  #: TreadmillConfig.to_dict() of every run
    rig: dict[str, str]  #: the simulated rig's `--rig-param` texts (the daemon reads their types)
    report: bool = True  #: write the session's report when the run ends


@dataclass(frozen=True)
class SweepPlan:
    """What a sweep folder holds: recorded in sweep.json and compared on resume."""

    experiment: str
    seed: int
    runs: int
    settings: dict[str, Any]
    rig: dict[str, str]  #: `--rig-param` KEY → VALUE text
    code: dict[str, Any] = field(default_factory=dict)  #: the code's commit (`code_commit`)

    def to_dict(self) -> dict[str, Any]:
        return {"kind": "sweep", "format_version": SWEEP_FORMAT, "experiment": self.experiment,
                "seed": self.seed, "runs": self.runs, "settings": self.settings, "rig": self.rig,
                "code": self.code}

    def session_name(self, index: int) -> str:
        return f"seed-{self.seed + index:04d}"

    def specs(self, root: Path, *, report: bool = True) -> list[RunSpec]:
        return [RunSpec(i, self.seed + i, str((root / "runs" / self.session_name(i)).resolve()),
                        self.settings, self.rig, report) for i in range(self.runs)]


def open_sweep(root: Path, plan: SweepPlan, *, allow_changed: bool = False) -> bool:
    """Check that `root` can hold `plan`; returns True if it is a sweep to resume. A sweep
    begun at another commit of the code is refused unless `allow_changed` (its runs so far would
    not be comparable with the rest). Creates nothing (`create_sweep` does, once every
    check has passed)."""
    path = root / SWEEP_NAME
    if not root.exists():
        return False
    if not path.is_file():
        raise SweepError(f"{root} exists and is not a sweep folder (no {SWEEP_NAME}); "
                         "choose a new --out")
    recorded = read_json(path)
    if not isinstance(recorded, dict) or recorded.get("format_version") != SWEEP_FORMAT:
        raise SweepError(f"{path}: not a sweep file of format {SWEEP_FORMAT}")
    asked = json.loads(json.dumps(plan.to_dict()))  # the same JSON types as the recorded one
    began, now = (recorded.pop("code", None) or {}).get("commit"), plan.code.get("commit")
    asked.pop("code")
    if began and now and began != now and not allow_changed:
        raise SweepError(f"{root} was begun at commit {began[:12]} and this is {now[:12]}: its runs "
                         "so far would not compare with the rest; use a new --out, or "
                         "--allow-changed to resume it anyway")
    for one in (recorded, asked):  # rig values compared as the daemon reads them: "3" == 3.0
        if isinstance(one.get("rig"), dict):  # (sweeps before --rig-param recorded numbers)
            one["rig"] = {k: typed_value(str(v)) for k, v in one["rig"].items()}
        if isinstance(one.get("settings"), dict):  # settings compared as they read back: a
            # setting added since the sweep began takes the value its absence means
            one["settings"] = json.loads(json.dumps(
                TreadmillConfig.from_dict(one["settings"]).to_dict()))
    keys = differing_keys(recorded, asked)
    if keys:
        raise SweepError(f"{root} holds a sweep with other settings ({', '.join(keys)} differ); "
                         "use a new --out for these settings, or the recorded ones to resume")
    return True


def create_sweep(root: Path, plan: SweepPlan) -> None:
    """Make the sweep folder and its sweep.json (kept as it is when resuming)."""
    (root / "runs").mkdir(parents=True, exist_ok=True)
    if not (root / SWEEP_NAME).is_file():
        write_atomic(root / SWEEP_NAME, json.dumps(plan.to_dict(), indent=1, sort_keys=True) + "\n")


def write_sweep_summary(root: Path, plan: SweepPlan, summaries: list[dict[str, Any]],
                        wall_s: float | None) -> dict[str, Any]:
    """Rewrite `<sweep>/summary.json` (kind "sweep") from the runs' summaries so far."""
    ordered = sorted(summaries, key=lambda s: s["seed"])
    summary = {"kind": "sweep", "format_version": SWEEP_FORMAT, "experiment": plan.experiment,
               "seed": plan.seed, "runs_planned": plan.runs, "complete": len(ordered) == plan.runs,
               **sweep_statistics(ordered), "sweep_wall_s": wall_s, "per_run": ordered}
    write_atomic(root / "summary.json", json.dumps(summary, indent=1, sort_keys=True) + "\n")
    return summary


Worker = Callable[[RunSpec], dict[str, Any]]
Outcome = tuple[RunSpec, dict[str, Any] | None, str | None]  #: spec, summary or None, error or None


#: Environment variables that size the thread pools of the numerical libraries (OpenMP,
#: which torch uses too, OpenBLAS, MKL), read when each library is first imported.
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def thread_budget(workers: int) -> int:
    """Threads each of `workers` local processes may use: the cores shared out, at least 1
    (two workers each running torch on every core would fight over the same cores)."""
    return max(1, (os.cpu_count() or 1) // workers)


@contextmanager
def thread_limits(threads: int) -> Iterator[None]:
    """Within the block, processes started from here (the pool's workers, and the simulated
    daemon each worker starts) let each numerical library use at most `threads` threads;
    the variables are put back afterwards."""
    saved = {name: os.environ.get(name) for name in THREAD_VARIABLES}
    os.environ.update({name: str(threads) for name in THREAD_VARIABLES})
    try:
        yield
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def run_local(specs: list[RunSpec], worker: Worker, workers: int) -> Iterator[Outcome]:
    """Run `specs` in a local process pool of `workers` processes, yielding as runs end."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    context = multiprocessing.get_context("spawn")
    with thread_limits(thread_budget(workers)), \
            ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
        futures = {pool.submit(worker, spec): spec for spec in specs}
        try:
            for future in as_completed(futures):
                yield _outcome(futures[future], future.result)
        except BaseException:
            for future in futures:
                future.cancel()
            raise


def connect_dask(address: str, timeout_s: float) -> Any:
    """A Dask distributed client of the scheduler at `address`, or a SweepError within
    `timeout_s` seconds naming the address."""
    try:
        from distributed import Client
    except ImportError:
        raise SweepError("--scheduler needs Dask distributed: pip install 'g2p-rig[cluster]'") from None
    try:
        return Client(address, timeout=f"{timeout_s}s", set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise SweepError(f"cannot reach the Dask scheduler at {address} within {timeout_s:g} s "
                         f"({type(exc).__name__}); start one (`dask scheduler`) or check "
                         "--scheduler") from None


def run_dask(client: Any, specs: list[RunSpec], worker: Worker) -> Iterator[Outcome]:
    """Run `specs` on the Dask cluster of `client`, yielding as runs end; closes the client."""
    from distributed import as_completed

    try:
        futures = client.map(worker, specs, key=[f"g2p-{Path(s.session_dir).name}-{s.index}"
                                                 for s in specs], pure=False)
        by_key = {f.key: spec for f, spec in zip(futures, specs, strict=True)}
        for future in as_completed(futures, loop=client.loop):
            yield _outcome(by_key[future.key], future.result)
    finally:
        client.close()


def _outcome(spec: RunSpec, result: Callable[[], dict[str, Any]]) -> Outcome:
    try:
        return spec, result(), None
    except LearnerError as exc:
        return spec, None, str(exc)
    except Exception as exc:  # a run's crash is reported with the others; a resume retries it
        return spec, None, f"{type(exc).__name__}: {exc}"
