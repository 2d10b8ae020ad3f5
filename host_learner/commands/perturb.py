"""`g2p perturb`: robustness to a strike in the air (the paper's Supplementary Figs. 5–6).

    g2p perturb --pi EP [--runs 50] [--impulse-ns 0.05]
    g2p perturb analyse SESSION [--window FIRST LAST] [--tolerance-deg 1] [--json]

Babbles, learns one Task A trajectory with 10 refinements, then runs it `--runs` times,
striking the limb just before cycle 10; reports how many cycles each run takes to come
back and the Floquet multipliers of cycles 12–20. Writes a session folder with its runs,
`figures/*.png` and `summary.json` (kind `perturb`). On a rig that cannot strike, the
operator strikes by hand, counted down to each struck run.

`analyse` reruns the analysis over a session's stored struck runs with another window,
tolerance or bootstrap, and writes nothing.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from host_learner.air.config import AirConfig, PerturbExperimentSettings
from host_learner.air.perturb_config import (
    PERTURB_OPTIONS,
    STRIKE_OPTIONS,
    PerturbSettings,
    StrikePlan,
)
from host_learner.commands.air_common import (
    add_air_args,
    air_config,
    experiment_settings,
    run_experiment,
)
from host_learner.commands.rig_args import add_rig_args
from host_learner.errors import ConfigError
from host_learner.settings import SettingError, add_options, flag_of, from_args


def register(subparsers: Any) -> None:
    parser = subparsers.add_parser("perturb", description=__doc__,
                                   formatter_class=argparse.RawDescriptionHelpFormatter)
    add_rig_args(parser)
    add_air_args(parser)
    add_options(parser, PerturbSettings, PERTURB_OPTIONS)
    add_options(parser, StrikePlan, STRIKE_OPTIONS)
    parser.set_defaults(func=run)
    actions = parser.add_subparsers(dest="perturb_command", metavar="analyse", required=False)
    analyse = actions.add_parser("analyse", help="rerun the analysis of a recorded session")
    analyse.add_argument("session", type=Path, help="a perturb session folder")
    add_options(analyse, PerturbSettings, ANALYSIS_OPTIONS, default_note="the session's")
    analyse.add_argument("--json", action="store_true", help="print one JSON object")
    analyse.set_defaults(func=run_analyse)


#: What `analyse` may change: how the recorded runs are read, not what was run.
ANALYSIS_OPTIONS = ("analysis_window", "tolerance_deg", "bootstrap")


def run_analyse(args: argparse.Namespace) -> int:
    """The struck runs of a recorded session, analysed under its settings with the options
    given; the headline printed (or one JSON object)."""
    from host_learner.air.experiments import AIR_EXPERIMENTS
    from host_learner.air.perturb import CYCLE_SAMPLES, analyse_session, return_times
    from host_learner.session import Session, SessionError

    session = Session.open_recorded(args.session)
    if session.kind != "perturb":
        raise SessionError(f"{args.session} is a {session.kind} session, not perturb")
    recorded = AIR_EXPERIMENTS["perturb"].read_settings(session.meta["config"]).perturb
    settings = from_args(recorded, args, ANALYSIS_OPTIONS)
    try:
        settings.check_against(int(session.meta["config"]["cycles"]), CYCLE_SAMPLES)
    except SettingError as exc:
        first, last = settings.analysis_window
        raise ConfigError(f"{flag_of(PerturbSettings, 'analysis_window')} {first} {last}: "
                          f"{exc.why}") from None
    runs, stability = analyse_session(session, settings)
    summary = {"session": str(session.root), **return_times(runs),
               "tolerance_deg": settings.tolerance_deg, "stability": stability.summary(),
               "run_results": [r.to_dict() for r in runs]}
    if args.json:
        print(json.dumps(summary, sort_keys=True))
        return 0
    st = summary["stability"]
    low, high = st["max_multiplier_ci"]
    first, last = st["window_cycles"]
    print(f"{len(runs)} struck runs, cycles {first}–{last}: largest multiplier "
          f"{st['max_multiplier']:.2f} ({100 * st['confidence']:.0f} % interval {low:.2f}–{high:.2f}), "
          + ("stable" if st["stable"] else "UNSTABLE"))
    median = summary["median_return_cycles"]
    print(f"{summary['runs_returned']} of {len(runs)} returned within {settings.tolerance_deg:g}°; median "
          + (f"{median:.2f} cycles after the strike" if median is not None else "—"))
    for r in runs:
        cycles = "did not return" if r.return_cycles is None else f"{r.return_cycles:.2f} cycles"
        print(f"  {r.run_id}  {cycles}")
    return 0


def run(args: argparse.Namespace) -> int:
    from host_learner.air.perturb import CYCLE_SAMPLES

    config = air_config(args)
    strike = experiment_settings(args, StrikePlan(), STRIKE_OPTIONS)
    plan = experiment_settings(args, PerturbSettings(), PERTURB_OPTIONS, strike=strike)
    try:
        plan.check_against(config.cycles, CYCLE_SAMPLES)
    except SettingError as exc:
        flags = {"cycles": flag_of(AirConfig, "cycles"),
                 "strike.window_ticks": flag_of(StrikePlan, "window_ticks")}
        raise ConfigError(f"{flags[exc.name]} {exc.value}: {exc.why}") from None
    return run_experiment(args, config, "perturb", PerturbExperimentSettings(plan))
