"""Running an evaluation plan's jobs: each a `g2p` command, as a user would type it, against
a simulated daemon (virtual clock, CURVE keys of its own), `workers` at a time.

    <out>/<entry>/seed-NNNN/        the job's session (docs/sessions.md)
    <out>/<entry>/seed-NNNN.json    what the job did: the job, exit status, wall time (s),
                                    the commit it ran at, and the command's JSON summary
                                    or its error line

Every job gets a daemon of its own, started for it and stopped after it: the run ids of a
session follow its folder's name, so the jobs `a/seed-0001` and `b/seed-0001` would
collide on one daemon (`run_id_conflict`), and a fresh rig is what a sweep's run gets.
Running the plan again keeps every finished job, the failed ones too (a failure is a
result, counted; `retry_failed` runs them again), and resumes a session that a stopped
runner left unfinished. The jobs run at one commit: a job recorded at another refuses the
run unless `allow_changed`.
"""

from __future__ import annotations

import json
import os
import queue
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from host_learner.evaluation.plan import Job, PlanError
from host_learner.session import SESSION_NAME
from host_learner.sweep import THREAD_VARIABLES, thread_budget
from protocol.files import write_atomic
from protocol.versions import code_commit

RESULT_FORMAT = 1


class Interrupted(Exception):
    """A job stopped by the runner itself (Ctrl-C, SIGTERM): not a result."""


@dataclass(frozen=True)
class JobResult:
    """A job's outcome as its result file holds it."""

    job: Job
    exit: int  #: the command's exit status (0: finished)
    wall_s: float
    code: dict[str, Any]  #: `code_commit()` of the runner
    summary: dict[str, Any] | None  #: the command's summary (`--json`), None when it failed
    error: str | None  #: the command's last stderr line when it failed

    def to_dict(self) -> dict[str, Any]:
        return {"format": RESULT_FORMAT, "job": self.job.to_dict(), "exit": self.exit,
                "wall_s": self.wall_s, "code": self.code, "summary": self.summary,
                "error": self.error}


def result_path(root: Path, job: Job) -> Path:
    return root / f"{job.name}.json"


def read_result(root: Path, job: Job) -> JobResult | None:
    """The job's recorded result, or None; a PlanError if it was recorded for other settings."""
    path = result_path(root, job)
    if not path.is_file():
        return None
    data = json.loads(path.read_text())
    if data.get("job") != job.to_dict():
        raise PlanError(f"{path} was recorded for other settings ({data.get('job')}); the plan now "
                        f"says {job.to_dict()}: use another --out, or remove the file")
    return JobResult(job, data["exit"], data["wall_s"], data["code"], data["summary"], data["error"])


def check_commit(results: list[JobResult], code: dict[str, Any], allow_changed: bool) -> None:
    """Refuse to add jobs at another commit than those already run (one evaluation, one
    commit) unless `allow_changed`; a dirty tree is refused likewise."""
    if allow_changed:
        return
    if code.get("dirty"):
        raise PlanError("the checkout has uncommitted changes: an evaluation runs at a commit "
                        "(commit first, or --allow-changed)")
    recorded = sorted({str(r.code["commit"]) for r in results if r.code.get("commit")})
    if recorded and recorded != [code.get("commit")]:
        raise PlanError(f"jobs of this evaluation ran at commit {recorded[0][:10]}, "
                        f"this code is {str(code.get('commit'))[:10]}: run it from that commit "
                        "(a git worktree), or --allow-changed")


def command_argv(job: Job, connection: list[str], session: Path, resume: bool) -> list[str]:
    """The `g2p` command line of `job` (the interpreter running this, its host_learner)."""
    return [sys.executable, "-m", "host_learner.cli", *job.command, *connection,
            "--session", str(session), "--seed", str(job.seed), *(["--resume"] if resume else []),
            *job.args, "--quiet", "--json", "--yes"]


def run_jobs(root: Path, jobs: list[Job], *, workers: int,
             on_result: Callable[[JobResult], None] = lambda result: None) -> list[JobResult]:
    """Run `jobs` (none of them finished yet), `workers` at a time; every result is written
    to its file and passed to `on_result` as it arrives, in the caller's thread."""
    from host_learner.local_daemon import KeySet, LocalDaemon

    todo: queue.SimpleQueue[Job] = queue.SimpleQueue()
    for job in jobs:
        todo.put(job)
    arrived: queue.SimpleQueue[JobResult | BaseException] = queue.SimpleQueue()
    code = code_commit()
    threads = str(thread_budget(workers))
    env = {**os.environ, **{name: threads for name in THREAD_VARIABLES}, "PYTHONUNBUFFERED": "1"}

    stopping = threading.Event()
    running: set[subprocess.Popen[str]] = set()
    lock = threading.Lock()

    def work() -> None:
        try:
            while not stopping.is_set():
                try:
                    job = todo.get_nowait()
                except queue.Empty:
                    return
                with tempfile.TemporaryDirectory(prefix="g2p-eval-") as tmp:
                    keys = KeySet.create(Path(tmp) / "keys")
                    with LocalDaemon.start(Path(tmp) / "daemon", keys, rig="sim", env=env, new_session=True,
                                           extra=LocalDaemon.rig_param_args(dict(job.rig))) as daemon:
                        connection = ["--pi", daemon.endpoint, "--keys", str(keys.host_dir),
                                      "--pi-key", str(keys.daemon_public)]
                        arrived.put(run_one(root, job, connection, env, code, (running, lock, stopping)))
        except BaseException as exc:  # a daemon that would not start: reported, not lost
            arrived.put(exc)

    pool = [threading.Thread(target=work, daemon=True) for _ in range(min(workers, len(jobs)))]
    for thread in pool:
        thread.start()
    results: list[JobResult] = []
    try:
        while len(results) < len(jobs):
            item = arrived.get()
            if isinstance(item, BaseException):
                raise item
            results.append(item)
            on_result(item)
    except BaseException:
        # Ctrl-C, SIGTERM or a worker's error: stop the jobs in flight (their sessions stay
        # resumable and no result is written for them) and let each worker stop its daemon
        stopping.set()
        with lock:
            for proc in running:
                proc.terminate()
        raise
    finally:
        for thread in pool:
            thread.join()
    return results


def run_one(root: Path, job: Job, connection: list[str], env: dict[str, str], code: dict[str, Any],
            registry: tuple[set[subprocess.Popen[str]], threading.Lock, threading.Event]) -> JobResult:
    """Run (or resume) one job's session and record its result; the job's process is in
    `registry` while it runs, so that a stopping runner can terminate it."""
    session = root / job.name
    session.parent.mkdir(parents=True, exist_ok=True)
    resume = (session / SESSION_NAME).is_file()
    running, lock, stopping = registry
    started = time.monotonic()
    with lock:
        if stopping.is_set():
            raise Interrupted(f"{job.name}: not started")
        proc = subprocess.Popen(command_argv(job, connection, session, resume), stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, env=env,
                                start_new_session=True)  # Ctrl-C reaches the runner alone
        running.add(proc)
    try:
        stdout, stderr = proc.communicate()
    finally:
        with lock:
            running.discard(proc)
    if stopping.is_set():  # terminated by a stopping runner: no result, the session resumes
        raise Interrupted(f"{job.name}: stopped")
    wall = time.monotonic() - started
    status, summary, error = proc.returncode, None, None
    if status == 0:
        try:
            printed = json.loads(stdout)
            summary = printed.get("summary", printed)
        except (ValueError, AttributeError):  # a failure of the job, not of the evaluation
            status, error = 1, f"exit 0 but its output is not a JSON object: {stdout[:200]!r}"
    else:
        lines = [line for line in stderr.splitlines() if line.strip()]
        error = lines[-1] if lines else f"exit {status} and nothing on stderr"
    result = JobResult(job, status, wall, code, summary, error)
    write_atomic(result_path(root, job), json.dumps(result.to_dict(), indent=1, sort_keys=True,
                                                    default=str) + "\n")
    return result
