"""Options and session set-up shared by `g2p air …` and `g2p track`: every bad value is
refused before anything is created on disk or sent to the rig."""

from __future__ import annotations

import argparse
import json
import secrets
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any, TypeVar

from host_learner.air.config import (
    AIR_OPTIONS,
    FEATURE_OPTIONS,
    SIM_JOINT_LIMITS_DEG,
    AirConfig,
    check_limits,
)
from host_learner.client import RigClient
from host_learner.commands.rig_args import add_yes_arg
from host_learner.errors import ConfigError, LearnerError
from host_learner.feedback_config import add_feedback_args, feedback_from_args
from host_learner.operator import Operator
from host_learner.profiles import apply_profile, options_under
from host_learner.session import Session, SessionError
from host_learner.settings import SettingError, add_options, dest_of
from host_learner.treadmill_session import check_session_name, default_root
from host_learner.view.live import add_view_args, experiment_view
from protocol.cli_args import number, seed_int

T = TypeVar("T")

#: Longest session folder name: run_ids are `<name>` plus at most 16 characters of suffix
#: (`-point_to_point-p9`), within the protocol's 96.
MAX_SESSION_NAME = 78


def add_air_args(parser: argparse.ArgumentParser, *, features: bool = True,
                 base: AirConfig | None = None) -> None:
    """--session, --resume, --allow-changed, --babble-session, --seed, the shared settings
    (AirConfig's `AIR_OPTIONS`; with `features` also the cycles and --feature-bounds) on
    top of `base` (default AirConfig()), --feedback and --delay-ms, --json and --quiet."""
    base = base or AirConfig()
    parser.set_defaults(air_base=base)
    parser.add_argument("--session", type=Path,
                        help="session directory to create (default sessions/<kind>-<time>), or "
                             "to continue with --resume")
    parser.add_argument("--resume", action="store_true",
                        help="continue --session after a crash or Ctrl-C with its recorded "
                             "settings (other options are not read): recorded runs and maps are "
                             "reused and checked, the rest run")
    parser.add_argument("--allow-changed", action="store_true",
                        help="resume, or reuse a babble, even though the rig's config changed")
    parser.add_argument("--babble-session", type=Path, metavar="OLD",
                        help="reuse OLD's babble and babble-only map (a `g2p babble` or treadmill "
                             "session) instead of babbling: every replicate starts from them, and "
                             "OLD's lag and babbling time are kept")
    parser.add_argument("--seed", type=seed_int, help="experiment seed (default: random, recorded)")
    add_options(parser, AirConfig, AIR_OPTIONS, base=base)
    if features:
        add_options(parser, AirConfig, FEATURE_OPTIONS, base=base)
        parser.add_argument("--feature-bounds", type=FEATURE_BOUND, nargs=2, metavar=("LOW", "HIGH"),
                            help="bounds of the random features, each in (0, 1] (default "
                                 f"{base.feature_low:g} {base.feature_high:g}, the paper's)")
    add_feedback_args(parser)
    parser.add_argument("--json", action="store_true",
                        help="print the summary as one JSON object (progress stays on stderr)")
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    add_yes_arg(parser)
    add_view_args(parser)


#: One of --feature-bounds: a fraction of the babbling range's half-span.
FEATURE_BOUND = number(float, low=0.0, high=1.0, low_open=True)


def air_config(args: argparse.Namespace) -> AirConfig:
    """The shared settings from the arguments: the profile's, then the options given (a
    ConfigError names a bad option, or one that contradicts the profile)."""
    names = AIR_OPTIONS + (FEATURE_OPTIONS if hasattr(args, "feature_bounds") else ())
    profile = args.profile or "default"
    base = apply_profile(profile, replace(args.air_base, profile=profile))
    config = options_under(profile, base, args, names)
    config = replace(config, feedback=feedback_from_args(args, config.rate_hz))
    if getattr(args, "feature_bounds", None) is not None:
        low, high = args.feature_bounds
        try:
            config = replace(config, feature_low=low, feature_high=high)
        except SettingError as exc:
            raise ConfigError(f"--feature-bounds {low:g} {high:g}: {exc.why}; give LOW below HIGH, "
                              "e.g. 0.2 0.8") from None
    return config


def experiment_settings(args: argparse.Namespace, base: T, names: tuple[str, ...],
                        **fixed: Any) -> T:
    """An experiment's own settings: `base` under the command's profile, then its options
    (and the `fixed` values, e.g. a nested plan)."""
    profile = args.profile or "default"
    return options_under(profile, apply_profile(profile, base), args, names, **fixed)


def session_root(args: argparse.Namespace, kind: str) -> Path:
    """The session directory to create, checked: a valid run_id prefix that does not exist
    (with --resume: the named session, which must exist)."""
    if getattr(args, "resume", False):
        if args.session is None:
            raise LearnerError("--resume: name the session to continue with --session DIR")
        if args.babble_session is not None:
            raise LearnerError("--resume with --babble-session: a resumed session keeps the babble "
                               "it has; give one or the other")
        return Path(args.session)
    root: Path = args.session or default_root(kind)
    check_session_name(root, MAX_SESSION_NAME)
    if root.exists():
        raise LearnerError(f"--session: {root} already exists; choose a new folder")
    return root


def open_air_session(client: RigClient, root: Path, args: argparse.Namespace, config: AirConfig,
                     kind: str, settings: Any,
                     check: Callable[[Any, dict[str, Any]], None] | None = None
                     ) -> tuple[Session, AirConfig, Any, Operator]:
    """The experiment's session after the daemon answered hello: created with `config` and
    the experiment's own `settings`, under the rig's measured lag and joint range where
    their options were not given (host_learner/rig_defaults.py), then `check`ed with the
    hello reply; or with --resume the recorded one, whose settings win; or created holding
    --babble-session's babble and map 0. Returns the session, the settings it runs with
    and the rig's operator (host_learner/operator.py). Every check runs before anything is
    created; the command that continues the session is set on `args`."""
    from host_learner.air.experiments import AIR_EXPERIMENTS
    from host_learner.treadmill_session import babble_source, check_resumable, import_babble

    experiment = AIR_EXPERIMENTS[kind]
    if getattr(args, "resume", False):
        from host_learner.air.runner import format_1_air

        session = Session.open(root)
        if session.kind != kind:
            raise SessionError(f"{root} is a {session.kind} session, not {kind}; "
                               f"resume it with its own command")
        if session.written_format < 2:
            raise SessionError(format_1_air(session, "resumed"))
        recorded = session.meta["config"]
        hello = client.hello()
        operator = Operator.for_rig(hello, yes=args.yes)
        check_resumable(session, hello, allow_changed=args.allow_changed)
        args.resume_command = resume_command(args, root)
        return session, AirConfig.from_dict(recorded), experiment.read_settings(recorded), operator
    from host_learner.rig_defaults import with_rig_lag, with_rig_limits

    source = None
    hello = client.hello()
    operator = Operator.for_rig(hello, yes=args.yes)
    config = with_rig_lag(config, hello, given=getattr(args, dest_of(AirConfig, "lag_ticks")) is not None,
                          profile=config.profile)
    settings = with_rig_limits(settings, hello, given=getattr(args, "joint_limits", None) is not None)
    if check is not None:
        check(settings, hello)
    if getattr(args, "babble_session", None) is not None:
        source, old = babble_source(args.babble_session, hello, allow_changed=args.allow_changed)
        config = replace(config, lag_ticks=old.lag_ticks, babble_s=old.babble_s,
                         babble_start=old.babble_start)
    seed = args.seed if args.seed is not None else secrets.randbits(32)
    session = Session.create(root, config=experiment.record(config, settings), seed=seed,
                             hello=hello)
    if source is not None:
        import_babble(source, session)
    args.resume_command = resume_command(args, root)
    return session, config, settings, operator


def resume_command(args: argparse.Namespace, root: Path) -> list[str]:
    """The command that continues the session at `root` after an interruption."""
    from host_learner.commands.rig_args import connection_argv

    words = ["g2p", args.command] + ([args.air_command] if getattr(args, "air_command", None) else [])
    yes = ["--yes"] if args.yes else []  # an unattended session resumes unattended
    return [*words, *connection_argv(args), "--session", str(root), "--resume", *yes]


def joint_limits_arg(parser: argparse.ArgumentParser) -> None:
    """--joint-limits: the rig's hip and knee limits (default: the range its calibration
    reached, advertised in hello, else the simulated rig's)."""
    (h0, h1), (k0, k1) = SIM_JOINT_LIMITS_DEG
    parser.add_argument("--joint-limits", type=number(float), nargs=4,
                        metavar=("HIP_MIN", "HIP_MAX", "KNEE_MIN", "KNEE_MAX"),
                        help=f"the rig's joint limits, degrees (default: the range the rig's "
                             f"calibration reached, else the simulated rig's {h0:g} {h1:g} "
                             f"{k0:g} {k1:g})")


def limits_from_args(args: argparse.Namespace) -> tuple[tuple[float, float], tuple[float, float]]:
    """((hip min, max), (knee min, max)) of --joint-limits, each lower below its upper (not
    given: the simulated rig's, which `open_air_session` replaces by the rig's own)."""
    if args.joint_limits is None:
        return SIM_JOINT_LIMITS_DEG
    h0, h1, k0, k1 = (float(v) for v in args.joint_limits)
    limits = ((h0, h1), (k0, k1))
    try:
        check_limits(limits)
    except SettingError as exc:
        raise ConfigError(f"--joint-limits: {exc.why}") from None
    return limits


def run_experiment(args: argparse.Namespace, config: AirConfig, kind: str, settings: Any,
                   check: Callable[[Any, dict[str, Any]], None] | None = None) -> int:
    """The one path of every air command once its options are checked: the session (new,
    resumed or reusing a babble; `check` sees a new one's settings before it is made), the
    experiment's steps on the daemon (with --view, the view serving beside them), its
    figures and summary, the headline printed (or the summary as JSON)."""
    root = session_root(args, kind)
    from host_learner.air.experiments import AIR_EXPERIMENTS, run_air
    from host_learner.air.runner import live_air_runner
    from host_learner.commands.rig_args import connect
    from host_learner.progress import Reporter

    t0 = time.monotonic()
    with connect(args) as client, experiment_view(args, client, root):
        session, config, settings, operator = open_air_session(client, root, args, config, kind,
                                                               settings, check)
        runner = live_air_runner(client, session, config, Reporter(quiet=args.quiet), operator)
        summary = run_air(runner, kind, settings, t0)
    emit(summary, args.json, AIR_EXPERIMENTS[kind].headline(summary))
    return 0


def emit(summary: dict[str, Any], as_json: bool, lines: list[str]) -> None:
    """Print the summary: one JSON object, or the human-readable lines and the folder."""
    if as_json:
        print(json.dumps(summary, sort_keys=True))
        return
    for line in lines:
        print(line)
    print(f"session: {summary['session']}")
