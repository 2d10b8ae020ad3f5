"""`g2p babble` and `g2p treadmill`: the G2P treadmill experiment against a daemon.

    g2p babble    --pi EP --session DIR            5 minutes of babbling + the babble-only map
    g2p treadmill --pi EP --session DIR            babble, then the reward-driven search
    g2p treadmill --pi EP --session DIR --resume   continue a crashed session
    g2p treadmill --pi EP --session NEW --babble-session OLD   reuse OLD's babble and map
"""

from __future__ import annotations

import argparse
import secrets
import shutil
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from host_learner.client import RigClient
from host_learner.commands.rig_args import add_rig_args, connect, connection_argv
from host_learner.cycle_shape import DIRECTIONS, CycleShape
from host_learner.errors import LearnerError
from host_learner.map_config import DEFAULT_LAG_TICKS
from host_learner.progress import Reporter
from host_learner.search import SearchConfig
from host_learner.session import Session, SessionError
from host_learner.treadmill_config import TreadmillConfig
from protocol.cli_args import non_negative_int, number, positive_float, positive_int, seed_int
from protocol.errors import ErrorCode, ProtocolError
from protocol.messages import check_run_id

#: Longest session folder name: it prefixes run_ids, which the suffixes (-babble, -a001-r2,
#: -survey0-0000) must keep within the protocol's 96 characters.
MAX_SESSION_NAME = 80


def register(subparsers: Any) -> None:
    for name in ("babble", "treadmill"):
        parser = subparsers.add_parser(name, description=__doc__,
                                       formatter_class=argparse.RawDescriptionHelpFormatter)
        add_rig_args(parser)
        add_session_args(parser, search=(name == "treadmill"))
        parser.set_defaults(func=run, babble_only=(name == "babble"))


def add_session_args(parser: argparse.ArgumentParser, *, search: bool = True,
                     seed_help: str = "session seed (default: random, recorded)") -> None:
    """Options of a session; `search` adds those of the reward-driven search."""
    parser.add_argument("--session", type=Path,
                        help="session directory (default sessions/<command>-<time>)")
    parser.add_argument("--seed", type=seed_int, help=seed_help)
    parser.add_argument("--resume", action="store_true", help="continue an existing session")
    parser.add_argument("--force", action="store_true",
                        help="resume even if the daemon's rig config has changed")
    parser.add_argument("--babble-session", type=Path,
                        help="reuse the babbling run and map of this session")
    add_search_args(parser, search=search)


def add_search_args(parser: argparse.ArgumentParser, *, search: bool = True) -> None:
    """The experiment's settings (what `config_from_args` reads) and --quiet; `search` adds
    the search's and the cycle's (`g2p babble` has neither)."""
    parser.add_argument("--babble-s", type=positive_float, default=300.0,
                        help="babbling duration, s (default %(default)s)")
    parser.add_argument("--lag-ticks", type=non_negative_int, metavar="N",
                        help="ticks from an activation to the kinematics it is paired with for "
                             f"training (default {DEFAULT_LAG_TICKS}; with --babble-session, that "
                             "session's)")
    if search:
        parser.add_argument("--max-explore", type=positive_int, default=SearchConfig.max_explore,
                            help="exploration attempts before giving up (default %(default)s)")
        parser.add_argument("--exploit", type=non_negative_int, default=SearchConfig.exploit_attempts,
                            help="exploitation attempts (default %(default)s)")
        parser.add_argument("--threshold", type=number(float), default=SearchConfig.threshold_mm,
                            help="reward that ends exploration, mm (default %(default)s)")
        add_cycle_args(parser)
    parser.add_argument("--curvature-samples", type=non_negative_int, metavar="N",
                        default=_default_curvature_samples(),
                        help="training samples each Levenberg–Marquardt epoch builds JᵀJ from; "
                             "0: all of them, exact LM (default %(default)s)")
    parser.add_argument("--quiet", action="store_true", help="no progress output")


def _default_curvature_samples() -> int:
    samples = TreadmillConfig().map.curvature_samples
    return 0 if samples is None else samples


def add_cycle_args(parser: argparse.ArgumentParser, *, inherit: bool = False) -> None:
    """--cycle-direction, --range-fraction and --smoothing-window. Defaults: CycleShape's, or
    with `inherit` None (the caller takes them from a session)."""
    shape = CycleShape()
    fallback = "the session's" if inherit else "%(default)s"
    parser.add_argument("--cycle-direction", choices=DIRECTIONS,
                        default=None if inherit else shape.direction,
                        help="hip_cos: hip follows cos θ, knee sin θ; hip_sin: the other way round, "
                             f"as in the authors' code (default {fallback})")
    parser.add_argument("--range-fraction", type=number(float, low=0.0, high=1.0, low_open=True),
                        nargs=2, metavar=("HIP", "KNEE"),
                        default=None if inherit else list(shape.range_fraction),
                        help="fraction of each joint's babbling half-span a feature of 1 reaches "
                             f"(default {fallback})")
    parser.add_argument("--smoothing-window", type=positive_int, metavar="N",
                        default=None if inherit else shape.smoothing_window,
                        help=f"circular moving-average window of the cycle, samples (default {fallback})")


def cycle_from_args(args: argparse.Namespace, base: CycleShape | None = None) -> CycleShape:
    """The cycle settings of the command line, options not given taken from `base` (a
    ConfigError names a bad value)."""
    base = base or CycleShape()
    fraction = base.range_fraction if args.range_fraction is None else args.range_fraction
    return replace(base,
                   direction=args.cycle_direction or base.direction,
                   range_fraction=(float(fraction[0]), float(fraction[1])),
                   smoothing_window=base.smoothing_window if args.smoothing_window is None
                   else args.smoothing_window)


def run(args: argparse.Namespace) -> int:
    with connect(args) as client:
        session = run_session(client, args, Reporter(quiet=args.quiet))
    print(f"session: {session.root}")
    if not args.babble_only:
        print(f"report: {session_report(session.root)}")
    return 0


def session_report(root: Path) -> Path:
    """Write the session's figures and HTML page; returns the page's path."""
    from host_learner.report import write_report

    return write_report(root)[1]


def config_from_args(args: argparse.Namespace) -> TreadmillConfig:
    """The session's settings from the command line (the parser has checked each number)."""
    base = TreadmillConfig()
    search, cycle = base.search, base.cycle
    if hasattr(args, "max_explore"):  # `g2p babble` has no search or cycle options
        search = replace(search, max_explore=args.max_explore, exploit_attempts=args.exploit,
                         threshold_mm=args.threshold)
        cycle = cycle_from_args(args)
    lag = DEFAULT_LAG_TICKS if args.lag_ticks is None else args.lag_ticks
    curvature = args.curvature_samples or None
    return TreadmillConfig(babble_s=args.babble_s, lag_ticks=lag, cycle=cycle,
                           search=search, map=replace(base.map, curvature_samples=curvature))


def open_session(client: RigClient, args: argparse.Namespace) -> tuple[Session, TreadmillConfig]:
    """Create or resume the session directory named by the arguments."""
    from host_learner.treadmill import check_resumable

    hello = client.hello()
    kind = "babble" if args.babble_only else "treadmill"
    root = args.session or Path("sessions") / f"{kind}-{time.strftime('%Y%m%d-%H%M%S')}"
    try:
        check_run_id(root.name)
        if len(root.name) > MAX_SESSION_NAME:
            raise ProtocolError(ErrorCode.BAD_RUN_ID, "too long")
    except ProtocolError:
        raise LearnerError(f"--session: the folder name {root.name!r} prefixes run_ids and must "
                           f"match [A-Za-z0-9_.-]{{1,{MAX_SESSION_NAME}}}") from None
    if args.resume:
        session = Session.open(root)
        check_resumable(session, hello, force=args.force)
        config = TreadmillConfig.from_dict(session.meta["config"])
        check_lag_option(args, session, config.lag_ticks)
        return session, config
    config = config_from_args(args)
    seed = args.seed if args.seed is not None else secrets.randbits(32)
    source = Session.open(args.babble_session) if args.babble_session else None
    if source is not None:  # everything about the source is checked before anything is made
        check_resumable(source, hello, force=args.force)
        babble_events(source)
        # the imported map 0 was trained on the source's pairing: keep it for all data
        source_lag = TreadmillConfig.from_dict(source.meta["config"]).lag_ticks
        check_lag_option(args, source, source_lag)
        config = replace(config, lag_ticks=source_lag)
    session = Session.create(root, config=config.to_dict(), seed=seed, hello=hello)
    if source is not None:
        import_babble(source, session)
    return session, config


def check_lag_option(args: argparse.Namespace, session: Session, recorded: int) -> None:
    """Refuse an explicit --lag-ticks that differs from the lag `session` recorded: its
    data (resumed, or a reused babble and map 0) were paired with that lag."""
    if args.lag_ticks is not None and args.lag_ticks != recorded:
        raise LearnerError(f"--lag-ticks {args.lag_ticks}: {session.root} was recorded with a lag of "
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
    """Copy a session's babbling run, babble-only map and their events into a new session."""
    events = babble_events(source)
    run_id = events["babble_run"]["run_id"]
    for suffix in (".csv", ".json"):
        shutil.copyfile(source.runs_dir / f"{run_id}{suffix}", target.runs_dir / f"{run_id}{suffix}")
    shutil.copyfile(source.map_path(0), target.map_path(0))
    for kind in ("babble_run", "babble_map"):
        fields = {k: v for k, v in events[kind].items() if k not in ("kind", "ts")}
        target.append_event(kind, **fields, imported_from=str(source.root))


def resume_command(args: argparse.Namespace, root: Path) -> list[str]:
    """The command that continues this session after an interruption."""
    if args.command == "demo":
        rig = [] if args.rig == "sim" else ["--rig", args.rig]
        return ["g2p", "demo", *rig, "--session", str(root), "--resume"]
    return ["g2p", args.command, *connection_argv(args), "--session", str(root), "--resume"]


def run_session(client: RigClient, args: argparse.Namespace, reporter: Reporter) -> Session:
    # torch is imported here, not at start-up, so light commands stay quick
    from host_learner.treadmill import ATTEMPT_HEADER, TreadmillExperiment

    session, config = open_session(client, args)
    args.resume_command = resume_command(args, session.root)
    experiment = TreadmillExperiment(client, session, config, reporter)
    if args.babble_only:
        experiment.prepare()
        return session
    reporter.line(ATTEMPT_HEADER)
    state = experiment.run()
    crossed = f"crossed {config.search.threshold_mm:g} mm at attempt {state.crossed_at}" \
        if state.crossed_at else "never crossed the threshold"
    reporter.line(f"{state.phase}: {state.attempts} attempts, {crossed}, best "
                  f"{state.best_reward_mm:.1f} mm")
    return session
