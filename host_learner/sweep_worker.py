"""One run of a sweep, as a worker process (local pool or Dask) executes it: a simulated
daemon of its own (fresh CURVE keys, port 0 and a ready file, virtual clock), then the
treadmill session, created or resumed in the run's folder."""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path
from typing import Any

from host_learner.report.summary import read_summary, treadmill_summary
from host_learner.session import SESSION_NAME, Session
from host_learner.sweep import RunSpec


def run_treadmill(spec: RunSpec) -> dict[str, Any]:
    """Run (or finish) the session of `spec`; returns its treadmill summary."""
    root = Path(spec.session_dir)
    done = read_summary(root) if (root / SESSION_NAME).is_file() else None
    if done is None or done.get("status") != "finished":
        _run_session(spec, root)
    session = Session.open(root)
    if spec.report:
        from host_learner.report import write_report

        write_report(root)
    return treadmill_summary(session)


def _run_session(spec: RunSpec, root: Path) -> None:
    from host_learner.client import RigClient
    from host_learner.local_daemon import KeySet, LocalDaemon
    from host_learner.treadmill import live_experiment
    from host_learner.treadmill_config import TreadmillConfig
    from host_learner.treadmill_session import check_resumable

    with tempfile.TemporaryDirectory(prefix="g2p-sweep-") as tmp:
        keys = KeySet.create(Path(tmp))
        with LocalDaemon.start(Path(tmp) / "daemon", keys, rig="sim", clock="virtual",
                               extra=LocalDaemon.rig_param_args(spec.rig)) as daemon, \
                RigClient(daemon.endpoint, keys.client_keys()) as client:
            hello = client.hello()
            if (root / SESSION_NAME).is_file():
                session = Session.open(root)
                check_resumable(session, hello, allow_changed=False)
            else:
                _clear_unstarted(root)
                session = Session.create(root, config=spec.settings, seed=spec.seed, hello=hello)
            config = TreadmillConfig.from_dict(session.meta["config"])
            live_experiment(client, session, config).run()


def _clear_unstarted(root: Path) -> None:
    """Remove a run folder that a crash left between its creation and its session.json: it
    can hold only the empty runs/ and maps/ folders and an empty events.jsonl."""
    if not root.exists():
        return
    leftovers = [p for p in root.rglob("*") if p.is_file() and p.stat().st_size > 0]
    if leftovers:
        raise RuntimeError(f"{root} has no session.json but holds {leftovers[0]}; remove it by hand")
    shutil.rmtree(root)
