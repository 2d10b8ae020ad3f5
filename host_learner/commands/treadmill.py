"""`g2p babble` and `g2p treadmill`: the G2P treadmill experiment against a daemon.

    g2p babble    --pi EP --session DIR            5 minutes of babbling + the babble-only map
    g2p treadmill --pi EP --session DIR            babble, then the reward-driven search
    g2p treadmill --pi EP --session DIR --resume   continue a crashed session
    g2p treadmill --pi EP --session NEW --babble-session OLD   reuse OLD's babble and map
"""

from __future__ import annotations

import argparse
import json
import secrets
from dataclasses import replace
from pathlib import Path
from typing import Any

from host_learner.client import RigClient
from host_learner.commands.rig_args import add_rig_args, add_yes_arg, connect, connection_argv
from host_learner.cycle_shape import CYCLE_OPTIONS, CycleShape
from host_learner.errors import ConfigError
from host_learner.feedback_config import add_feedback_args, feedback_from_args
from host_learner.map_config import DEFAULT_LAG_TICKS
from host_learner.operator import Operator
from host_learner.profiles import apply_profile, options_under
from host_learner.progress import Reporter
from host_learner.recording import Divergence
from host_learner.search import SearchConfig
from host_learner.session import Session, SessionError
from host_learner.settings import add_options
from host_learner.treadmill_config import TreadmillConfig
from host_learner.treadmill_session import SessionRequest, default_root, open_treadmill_session
from host_learner.view.live import add_view_args, experiment_view
from protocol.cli_args import non_negative_int, seed_int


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
    parser.add_argument("--allow-changed", action="store_true",
                        help="resume even if the daemon's rig config has changed")
    parser.add_argument("--babble-session", type=Path,
                        help="reuse the babbling run and map of this session")
    parser.add_argument("--json", action="store_true",
                        help="at the end print one JSON object (session, report, state and the "
                             "summary `g2p show --json` gives) instead of the closing lines; "
                             "progress still goes to stderr")
    add_view_args(parser)
    add_search_args(parser, search=search)


def add_search_args(parser: argparse.ArgumentParser, *, search: bool = True) -> None:
    """The experiment's settings (what `config_from_args` reads) and --quiet; `search` adds
    the search's and the cycle's (`g2p babble` has neither)."""
    add_options(parser, TreadmillConfig, ("profile", "babble_s", "babble_start"))
    if search:
        add_options(parser, TreadmillConfig, ("refine",))
    add_options(parser, TreadmillConfig, ("lag_ticks",),
                default_note=f"the rig's calibrated lag, else {DEFAULT_LAG_TICKS}; with "
                             "--babble-session, that session's")
    if search:
        add_options(parser, SearchConfig, SEARCH_OPTIONS)
        add_cycle_args(parser)
        add_feedback_args(parser)
    parser.add_argument("--curvature-samples", type=non_negative_int, metavar="N",
                        help="training samples each Levenberg–Marquardt epoch builds JᵀJ from; "
                             f"0: all of them, exact LM (default {_default_curvature_samples()})")
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    add_yes_arg(parser)


#: The search's settings `g2p treadmill` takes as options.
SEARCH_OPTIONS = ("max_explore", "exploit_attempts", "threshold_mm", "exploit", "sigma_scale")


def _default_curvature_samples() -> int:
    samples = TreadmillConfig().map.curvature_samples
    return 0 if samples is None else samples


def add_cycle_args(parser: argparse.ArgumentParser, *, inherit: bool = False) -> None:
    """--cycle-direction, --range-fraction and --smoothing-window; with `inherit` the help
    says an option not given keeps the session's value."""
    add_options(parser, CycleShape, CYCLE_OPTIONS, default_note="the session's" if inherit else None)


def config_from_args(args: argparse.Namespace) -> TreadmillConfig:
    """The session's settings from the command line: the profile's, then the options given
    (a ConfigError names a bad option, or one that contradicts the profile)."""
    profile = args.profile or "default"
    base = apply_profile(profile, TreadmillConfig(profile=profile))
    search, cycle, feedback = base.search, base.cycle, base.feedback
    if hasattr(args, "max_explore"):  # `g2p babble` has no search, cycle or feedback options
        search = options_under(profile, search, args, SEARCH_OPTIONS)
        cycle = options_under(profile, cycle, args, CYCLE_OPTIONS)
        feedback = feedback_from_args(args, base.rate_hz)
    curvature = base.map.curvature_samples
    if args.curvature_samples is not None:
        curvature = args.curvature_samples or None  # 0: all of them
        if curvature != base.map.curvature_samples and profile != "default":
            raise ConfigError(f"--curvature-samples {args.curvature_samples} contradicts --profile "
                              f"{profile}, which trains with every sample (0)")
    names = ("babble_s", "babble_start", "lag_ticks") + (("refine",) if hasattr(args, "refine") else ())
    return options_under(profile, base, args, names, cycle=cycle, search=search, feedback=feedback,
                         map=replace(base.map, curvature_samples=curvature))


def run(args: argparse.Namespace) -> int:
    with connect(args) as client:
        session = run_session(client, args, Reporter(quiet=args.quiet))
    print_outcome(args, session)
    return 0


def print_outcome(args: argparse.Namespace, session: Session, wall_s: float | None = None) -> None:
    """The closing lines on stdout (the session folder, the report page a search writes, and
    `wall_s`, s, if given), or with --json one object holding them and the summary."""
    report = None if args.babble_only else session_report(session.root).resolve()
    root = session.root.resolve()
    if args.json:
        from host_learner.report.summary import treadmill_summary
        from host_learner.session_index import state_of

        summary = treadmill_summary(session)
        print(json.dumps({"session": str(root), "report": None if report is None else str(report),
                          "state": state_of(summary), "wall_s": wall_s, "summary": summary},
                         sort_keys=True))
        return
    print(f"session: {root}" + ("" if wall_s is None else f"  ({wall_s:.0f} s)"))
    if report is not None:
        print(f"report: {report}")


def session_report(root: Path) -> Path:
    """Write the session's figures and HTML page; returns the page's path."""
    from host_learner.report import write_report

    return write_report(root)[1]


def session_request(args: argparse.Namespace) -> SessionRequest:
    """The session the command line names, with its settings and seed."""
    kind = "babble" if args.babble_only else "treadmill"
    return SessionRequest(root=args.session or default_root(kind), config=config_from_args(args),
                          seed=args.seed if args.seed is not None else secrets.randbits(32),
                          resume=args.resume, allow_changed=args.allow_changed,
                          babble_session=args.babble_session, lag_ticks=args.lag_ticks, kind=kind)


def resume_command(args: argparse.Namespace, root: Path) -> list[str]:
    """The command that continues this session after an interruption."""
    if args.command == "demo":
        rig = [] if args.rig == "sim" else ["--rig", args.rig]
        return ["g2p", "demo", *rig, "--session", str(root), "--resume"]
    yes = ["--yes"] if args.yes else []  # an unattended session resumes unattended
    return ["g2p", args.command, *connection_argv(args), "--session", str(root), "--resume", *yes]


def run_session(client: RigClient, args: argparse.Namespace, reporter: Reporter) -> Session:
    """Open the session against the daemon (its hello first: a bad key or a dead daemon
    fails before torch is imported), then run the experiment to its end; with --view, the
    view serves beside it (its port is taken before the session is made)."""
    request = session_request(args)  # the settings' checks first: no daemon needed for those
    with experiment_view(args, client, request.root):
        hello = client.hello()
        operator = Operator.for_rig(hello, yes=args.yes)
        session, config = open_treadmill_session(request, hello)
        args.resume_command = resume_command(args, session.root)
        from host_learner.treadmill import live_experiment  # torch, once the daemon answered

        experiment = live_experiment(client, session, config, reporter, operator)
        try:
            if args.babble_only:
                experiment.babble()
                return session
            state = experiment.run()
        except Divergence as exc:
            raise SessionError(f"{session.root} cannot be resumed: recomputing its record, {exc} "
                               f"(`g2p replay {session.root}` shows the same)") from None
    crossed = f"crossed {config.search.threshold_mm:g} mm at attempt {state.crossed_at}" \
        if state.crossed_at else "never crossed the threshold"
    reporter.line(f"{state.phase}: {state.attempts} attempts, {crossed}, best "
                  f"{state.best_reward_mm:.1f} mm")
    return session
