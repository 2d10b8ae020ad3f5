"""Opening the session of a treadmill experiment: a new one, a resumed one, or a new one
that reuses another session's babble and map 0 (no torch here)."""

from __future__ import annotations

import shutil
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from host_learner.errors import LearnerError
from host_learner.recording import base_run_id
from host_learner.rig_defaults import with_rig_lag
from host_learner.session import Session, SessionError
from host_learner.treadmill_config import TreadmillConfig
from host_learner.user_config import sessions_root
from protocol.errors import ErrorCode, ProtocolError
from protocol.messages import check_run_id

#: Longest session folder name: it prefixes run_ids, which the suffixes (-babble, -a001-r2,
#: -survey0-0000) must keep within the protocol's 96 characters.
MAX_SESSION_NAME = 80


@dataclass(frozen=True)
class SessionRequest:
    """Which session to open and how (the command line's choices)."""

    root: Path
    config: TreadmillConfig  #: the settings of a new session (a resumed one keeps its own)
    seed: int  #: the seed of a new session
    resume: bool = False
    allow_changed: bool = False  #: resume (or reuse a babble) even if the rig's config hash changed
    babble_session: Path | None = None  #: reuse this session's babble and map 0
    lag_ticks: int | None = None  #: the lag asked for explicitly (None: not given)
    kind: str = "treadmill"  #: "babble" for `g2p babble`: a babble and map 0, no search


def default_root(kind: str) -> Path:
    """sessions/<kind>-<local time> for a session not named on the command line."""
    return sessions_root() / f"{kind}-{time.strftime('%Y%m%d-%H%M%S')}"


def open_treadmill_session(request: SessionRequest,
                           hello: dict[str, Any]) -> tuple[Session, TreadmillConfig]:
    """Create or resume the session, against the daemon whose hello reply is `hello`.
    Every check runs before anything is made."""
    root = request.root
    check_session_name(root)
    if request.resume:
        session = Session.open(root)
        if session.kind != request.kind:
            use = (f"; reuse its babble with g2p {request.kind} --babble-session {root}"
                   if session.kind == "babble" else "; resume it with its own command")
            raise SessionError(f"{root} is a {session.kind} session, not {request.kind}{use}")
        check_resumable(session, hello, allow_changed=request.allow_changed)
        config = TreadmillConfig.from_dict(session.meta["config"])
        check_lag(request.lag_ticks, session, config.lag_ticks)
        return session, config
    config = with_rig_lag(request.config, hello, given=request.lag_ticks is not None,
                          profile=request.config.profile)
    source = None
    if request.babble_session is not None:
        source, source_config = babble_source(request.babble_session, hello,
                                              allow_changed=request.allow_changed)
        check_lag(request.lag_ticks, source, source_config.lag_ticks)
        config = replace(config, lag_ticks=source_config.lag_ticks, babble_s=source_config.babble_s,
                         babble_start=source_config.babble_start)
    recorded = config.to_dict() | ({"kind": "babble"} if request.kind == "babble" else {})
    session = Session.create(root, config=recorded, seed=request.seed, hello=hello)
    if source is not None:
        import_babble(source, session)
    return session, config


def check_session_name(root: Path, longest: int = MAX_SESSION_NAME) -> None:
    """The folder name prefixes run_ids: refuse one the protocol would refuse, or one longer
    than `longest` (what the experiment's run_id suffixes leave)."""
    try:
        check_run_id(root.name)
        if len(root.name) > longest:
            raise ProtocolError(ErrorCode.BAD_RUN_ID, "too long")
    except ProtocolError:
        raise LearnerError(f"--session: the folder name {root.name!r} prefixes run_ids and must "
                           f"match [A-Za-z0-9_.-]{{1,{longest}}}") from None


def babble_source(path: Path, hello: dict[str, Any], *,
                  allow_changed: bool) -> tuple[Session, TreadmillConfig]:
    """The session whose babble and map 0 a new session reuses (`--babble-session`), checked
    (the same rig config unless `allow_changed`, its babble files whole), and its settings as they
    read back: the new session keeps their lag, on which map 0 was trained, and the babble's
    length and start."""
    source = Session.open(path)
    check_resumable(source, hello, allow_changed=allow_changed)
    babble_events(source)
    return source, TreadmillConfig.from_dict(source.meta["config"])


def check_resumable(session: Session, hello: dict[str, Any], *, allow_changed: bool) -> None:
    """Refuse to resume against a daemon whose rig config differs (unless `allow_changed`)."""
    was = session.meta["hello"].get("rig_config_hash")
    now = hello.get("rig_config_hash")
    if was != now and not allow_changed:
        raise SessionError(
            f"{session.root}: recorded against rig {session.meta['hello'].get('rig')} config "
            f"{str(was)[:12]}, the daemon now has {hello.get('rig')} config {str(now)[:12]} "
            "(use --allow-changed to resume anyway)")


def check_lag(asked: int | None, session: Session, recorded: int) -> None:
    """Refuse an explicit lag that differs from the lag `session` recorded: its data
    (resumed, or a reused babble and map 0) were paired with that lag."""
    if asked is not None and asked != recorded:
        raise LearnerError(f"--lag-ticks {asked}: {session.root} was recorded with a lag of "
                           f"{recorded} ticks, and a session that resumes or reuses it keeps its own")


def babble_events(source: Session) -> dict[str, dict[str, Any]]:
    """The babble_run and babble_map events of a session whose babble files are all there."""
    events = {e["kind"]: e for e in source.events() if e["kind"] in ("babble_run", "babble_map")}
    if "babble_map" not in events:
        raise SessionError(f"{source.events_path}: the session has no babble-only map yet")
    source.load_run(events["babble_run"]["run_id"])  # present and complete
    if not source.map_path(0).is_file():
        raise SessionError(f"{source.map_path(0)} does not exist")
    return events


def import_babble(source: Session, target: Session) -> None:
    """Copy a session's babbling run, babble-only map and their events into a new session;
    the babble_run event keeps the seed the babble was drawn from."""
    events = babble_events(source)
    run_id = events["babble_run"]["run_id"]
    for suffix in (".csv", ".json"):
        shutil.copyfile(source.runs_dir / f"{run_id}{suffix}", target.runs_dir / f"{run_id}{suffix}")
    shutil.copyfile(source.map_path(0), target.map_path(0))
    for kind in ("babble_run", "babble_map"):
        fields = {k: v for k, v in events[kind].items() if k not in ("kind", "ts")}
        if kind == "babble_run":
            fields["seed"] = babble_origin(source, events["babble_run"])[0]
        target.append_event(kind, **{**fields, "imported_from": str(source.root)})


def babble_origin(session: Session, babble_run: dict[str, Any] | None) -> tuple[int, str]:
    """The seed a session's babble was drawn from and the run_id it was first asked under,
    given its `babble_run` event (None: not babbled yet): the session's own, or for a babble
    imported from another session (`--babble-session`) that session's."""
    if babble_run is None or "imported_from" not in babble_run:
        return session.seed, f"{session.name}-babble"
    run_id = base_run_id(babble_run["run_id"])
    if "seed" in babble_run:
        return int(babble_run["seed"]), run_id
    # imported before the seed was logged: the source session's
    return Session.open(Path(babble_run["imported_from"])).seed, run_id
