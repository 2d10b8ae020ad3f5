"""Every air experiment in one shape, registered by kind: its steps on an `AirRunner`, the
figures and numbers drawn from their result, and its headline lines.

    steps(runner, settings) → result        the runs, fits and recorded step numbers
    render(session, config, settings, result, out) → numbers   figures into out/, summary numbers
    headline(summary) → lines                what `g2p air …`, `show`, `report` and `sessions` print

`settings` is the experiment's own settings dataclass (`settings_type`, host_learner/air/
config.py), read back from the session's recorded `config` beside its AirConfig, so a
command, its resume and `g2p replay` run the same steps on the same settings; only the
runner differs (live, resuming, or the recording alone).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from host_learner.air.config import (
    MIN_BOX_REPLICATES,
    AirConfig,
    CoverageSettings,
    GeneralizeSettings,
    PerturbExperimentSettings,
    SingleSettings,
    TrackSettings,
)
from host_learner.air.log import CheckingAirLog
from host_learner.air.runner import AirRunner, format_1_air
from host_learner.progress import Reporter
from host_learner.recording import Recording
from host_learner.session import Session, SessionError
from host_learner.settings import read


@dataclass(frozen=True)
class AirExperiment:
    """One kind of air experiment."""

    kind: str
    settings_type: type  #: the experiment's own settings (a settings dataclass)
    steps: Callable[[AirRunner, Any], Any]
    render: Callable[[Session, AirConfig, Any, Any, Path], dict[str, Any]]
    headline: Callable[[dict[str, Any]], list[str]]
    short: Callable[[dict[str, Any]], str]  #: the headline number, for `g2p sessions`

    def record(self, config: AirConfig, settings: Any) -> dict[str, Any]:
        """session.json's `config`: the shared settings, the kind, the experiment's own."""
        return {**config.to_dict(), "kind": self.kind, **asdict(settings)}

    def read_settings(self, recorded: dict[str, Any]) -> Any:
        """The experiment's own settings from session.json's `config` (ConfigError)."""
        shared = {f.name for f in fields(AirConfig)}
        return read(self.settings_type, recorded, ignore={"kind", *shared})


# -- Task A -----------------------------------------------------------------------------------


def _single_steps(runner: AirRunner, settings: SingleSettings) -> list[Any]:
    from host_learner.air.task_a import replicate_seed, run_replicate

    replicates = []
    for r in runner.steps("replicates", settings.replicates):
        rep = run_replicate(runner, r - 1, replicate_seed(runner.session.seed, r - 1),
                            settings.attempts, trajectory=settings.trajectory,
                            shared_babble=settings.shared_babble, error=settings.error)
        replicates.append(rep)
        runner.note(f"replicate {r}: m.s.e. per attempt (deg²) "
                    + " ".join(f"{m:.1f}" for m in rep.mse_deg2) + f"; LM iterations {rep.epochs}")
    return replicates


def _single_render(session: Session, config: AirConfig, settings: SingleSettings,
                   replicates: list[Any], out: Path) -> dict[str, Any]:
    from host_learner.air import figures
    from host_learner.air.task_a import summarise
    from host_learner.trajectory import N_SPOKES

    first = replicates[0]
    figures.desired_vs_actual(first.desired_deg[0],
                              {f"attempt {k}": a for k, a in enumerate(first.actual_deg, 1)},
                              config.rate_hz, N_SPOKES * config.cycle.samples_per_segment,
                              out / "task_a_tracking.png",
                              "Task A, replicate 1: desired vs actual joint angles")
    mse = np.array([r.mse_deg2 for r in replicates])
    figures.mse_per_attempt(mse, out / "task_a_mse.png",
                            f"Task A: tracking m.s.e. per attempt ({len(replicates)} replicate"
                            f"{'s' if len(replicates) > 1 else ''})")
    numbers = summarise(replicates)
    if len(replicates) >= MIN_BOX_REPLICATES:
        figures.epochs_boxplot(np.array([r.epochs for r in replicates]), numbers["epochs_labels"],
                               config.map.max_fail, out / "task_a_iterations.png",
                               f"LM iterations over {len(replicates)} replicates")
    return {**numbers, "run_s": sum(r.run_s for r in replicates),
            "replicate_results": [r.to_dict() for r in replicates]}


def _single_headline(s: dict[str, Any]) -> list[str]:
    return [
        "median m.s.e. per attempt (deg²): "
        + " ".join(f"{m:.1f}" for m in s["median_mse_deg2_per_attempt"]),
        f"median LM iterations: {s['median_epochs']} ({', '.join(s['epochs_labels'])})",
        f"m.s.e. of the last attempt below the first in {100 * s['share_mse_last_below_first']:.0f} %"
        f" of replicates; wall {s['wall_s']:.0f} s",
    ]


# -- Task B -----------------------------------------------------------------------------------


def _generalize_steps(runner: AirRunner, settings: GeneralizeSettings) -> Any:
    from host_learner.air.task_b import run_task_b

    return run_task_b(runner, runner.session.seed, settings.train, settings.test)


def _generalize_render(session: Session, config: AirConfig, settings: GeneralizeSettings, result: Any,
                       out: Path) -> dict[str, Any]:
    from host_learner.air import figures
    from host_learner.trajectory import N_SPOKES

    numbers: dict[str, Any] = result.summary()
    figures.test_bars(np.array(result.refined_mse_deg2), np.array(result.babble_mse_deg2),
                      out / "task_b_test_mse.png",
                      f"Task B: {settings.test} unseen trajectories after {settings.train} "
                      "refinements")
    example = result.example
    figures.desired_vs_actual(example["desired"], {"babble-only map": example["babble_actual"],
                                                   "refined map": example["refined_actual"]},
                              config.rate_hz, N_SPOKES * config.cycle.samples_per_segment,
                              out / "task_b_example.png",
                              "Task B, unseen trajectory a: desired vs actual joint angles")
    figures.percent_histogram(np.array(numbers["percent_difference"]), out / "task_b_percent.png",
                              f"Task B: refined better on {100 * numbers['share_refined_better']:.0f} %"
                              " of unseen trajectories")
    return numbers


def _generalize_headline(s: dict[str, Any]) -> list[str]:
    return [
        f"refined map better on {100 * s['share_refined_better']:.0f} % of {s['test_trajectories']} "
        f"unseen trajectories; median m.s.e. {s['median_refined_mse_deg2']:.1f} deg² refined, "
        f"{s['median_babble_mse_deg2']:.1f} deg² babble-only "
        f"(median difference {s['median_percent_difference']:.1f} %)",
        f"babble-only map unchanged: {s['babble_map_unchanged']}; wall {s['wall_s']:.0f} s",
    ]


# -- coverage ---------------------------------------------------------------------------------


def _coverage_steps(runner: AirRunner, settings: CoverageSettings) -> Any:
    from host_learner.air.coverage import run_coverage

    limits = np.asarray(settings.joint_limits_deg, dtype=np.float64)
    return run_coverage(runner, runner.session.seed, limits)


def _coverage_render(session: Session, config: AirConfig, settings: CoverageSettings, result: Any,
                     out: Path) -> dict[str, Any]:
    from host_learner.air import figures

    limits = np.asarray(settings.joint_limits_deg, dtype=np.float64)
    figures.coverage(result.babble_deg, limits, result.task_deg, result.numbers["share_near_limits"],
                     out / "coverage.png", "Babbling vs one cyclical task in the air")
    return dict(result.numbers)


def _coverage_headline(n: dict[str, Any]) -> list[str]:
    return [
        f"{100 * n['share_near_limits']:.1f} % of babbling samples lie within 5 % of a joint limit "
        f"(hip {100 * n['share_near_limits_per_joint']['hip']:.1f} %, knee "
        f"{100 * n['share_near_limits_per_joint']['knee']:.1f} %; the paper: 84.3 %); task cycles "
        f"{100 * n['task_share_near_limits']:.1f} %",
    ]


# -- tracking ---------------------------------------------------------------------------------


@dataclass
class TrackResult:
    """Every trajectory tracked, with the babbling range and the warnings about it."""

    tracked: list[Any]
    joint_range: Any
    warnings: list[str]


def _track_steps(runner: AirRunner, settings: TrackSettings) -> TrackResult:
    from host_learner.air.tracking import track
    from host_learner.air.waypoints import check_within, load

    trajectories = [load(Path(path)) for path in settings.trajectories]
    babbled = runner.babble(runner.session.name, runner.session.seed)
    jr = babbled.joint_range
    low = np.subtract(jr.centre_deg, jr.half_span_deg)
    high = np.add(jr.centre_deg, jr.half_span_deg)
    results, warnings = [], []
    for waypoints in trajectories:
        found = check_within(waypoints, low, high, "outside the babbling range")
        for message in found:
            runner.report.notice(f"g2p: warning: {message}")
        warnings += found
        results.append(track(runner, waypoints, babbled.inverse_map, settings.repeats))
    return TrackResult(results, jr, warnings)


def _track_render(session: Session, config: AirConfig, settings: TrackSettings, result: TrackResult,
                  out: Path) -> dict[str, Any]:
    from host_learner.air import figures

    for tracked in result.tracked:
        s = tracked.summary()
        figures.tracking(tracked.desired_deg, tracked.actual_deg, tracked.holds, config.rate_hz,
                         s["rmse_deg"], out / f"track_{tracked.label}.png",
                         f"{tracked.label}: desired vs actual ({s['repetitions']} repetitions)")
        errors = {f"{j} overall": np.concatenate([(tracked.desired_deg - a)[tracked.scored, i]
                                                  for a in tracked.actual_deg])
                  for i, j in enumerate(("hip", "knee"))}
        if tracked.holds.any():
            for i, j in enumerate(("hip", "knee")):
                errors[f"{j} holds"] = np.concatenate([(tracked.desired_deg - a)[tracked.holds, i]
                                                       for a in tracked.actual_deg])
        figures.error_boxplots(errors, out / f"track_{tracked.label}_errors.png",
                               f"{tracked.label}: tracking errors over all repetitions")
    return {"trajectories": [t.summary() for t in result.tracked],
            "babble_range_warnings": result.warnings, "babble_range": result.joint_range.to_dict()}


def _track_headline(summary: dict[str, Any]) -> list[str]:
    lines = []
    for s in summary["trajectories"]:
        hold = s["hold_rmse_deg"]
        held = "" if hold is None else (f"; second half of holds hip {hold['hip']:.1f}°, knee "
                                        f"{hold['knee']:.1f}°")
        lines.append(f"{s['label']}: RMSE hip {s['rmse_deg']['hip']:.1f}°, knee "
                     f"{s['rmse_deg']['knee']:.1f}°{held} ({s['repetitions']} repetitions)")
    return lines


# -- perturbation -----------------------------------------------------------------------------


def _perturb_steps(runner: AirRunner, settings: PerturbExperimentSettings) -> Any:
    from host_learner.air.perturb import run_perturb

    return run_perturb(runner, runner.session.seed, settings.perturb)


def _perturb_render(session: Session, config: AirConfig, settings: PerturbExperimentSettings,
                    result: Any,
                    out: Path) -> dict[str, Any]:
    from host_learner.air import perturb_figures as figures

    plan = result.settings
    strike, window = plan.strike.cycle, plan.analysis_window
    shown = (max(1, strike - 5), min(config.cycles, strike + 5))
    figures.struck_angles(result.angles_deg, result.cycle_samples, config.rate_hz, strike, shown,
                          plan.strike.window(result.cycle_samples), out / "perturb_angles.png",
                          f"{plan.runs} runs struck before cycle {strike} "
                          f"({plan.strike.impulse_ns:g} N·s): joint angles, cycles "
                          f"{shown[0]}–{shown[1]}")
    stability = result.stability
    figures.return_maps(result.angles_deg, result.cycle_samples, stability, strike,
                        max(1, strike - 5), out / "perturb_return_maps.png",
                        f"Poincaré sections of {plan.runs} struck runs (S* over cycles "
                        f"{window[0]}–{window[1]}; cycle {strike} in red)")
    figures.multipliers(stability, out / "perturb_multipliers.png",
                        f"Floquet multipliers, cycles {window[0]}–{window[1]} of "
                        f"{plan.runs} runs: largest {stability.max_magnitude:.2f} "
                        f"({'stable' if stability.stable else 'UNSTABLE'})")
    numbers: dict[str, Any] = result.summary()
    return numbers


def _perturb_headline(s: dict[str, Any]) -> list[str]:
    st = s["stability"]
    low, high = st["max_multiplier_ci"]
    median = s["median_return_cycles"]
    stable = st["stable"]
    return [
        f"largest multiplier {st['max_multiplier']:.2f} at {st['max_multiplier_phase_pct']:.0f} % of "
        f"the cycle ({100 * st['confidence']:.0f} % interval {low:.2f}–{high:.2f}): "
        + ("every multiplier below 1 (stable)" if stable else
           f"UNSTABLE at {len(st['unstable_phases_pct'])} of 100 phases"),
        f"{s['runs_returned']} of {s['runs']} runs returned within {s['tolerance_deg']:g}° of "
        f"their steady cycle; median "
        + (f"{median:.2f} cycles after the strike" if median is not None else "—")
        + f"; wall {s['wall_s']:.0f} s",
    ]


def _single_short(s: dict[str, Any]) -> str:
    mse = s["median_mse_deg2_per_attempt"]
    return f"median m.s.e. {mse[0]:.1f} → {mse[-1]:.1f} deg²"


def _generalize_short(s: dict[str, Any]) -> str:
    return f"refined better on {100 * s['share_refined_better']:.0f} %"


def _coverage_short(s: dict[str, Any]) -> str:
    return f"{100 * s['share_near_limits']:.1f} % near limits"


def _track_short(s: dict[str, Any]) -> str:
    return "; ".join(f"{t['label']} RMSE {t['rmse_deg']['hip']:.1f}°/{t['rmse_deg']['knee']:.1f}°"
                     for t in s["trajectories"])


def _perturb_short(s: dict[str, Any]) -> str:
    return f"max |λ| {s['stability']['max_multiplier']:.2f}, {s['runs_returned']}/{s['runs']} returned"


#: kind (session.json's config.kind, summary.json's kind) → its experiment.
AIR_EXPERIMENTS: dict[str, AirExperiment] = {e.kind: e for e in (
    AirExperiment("air-single", SingleSettings, _single_steps, _single_render, _single_headline,
                  _single_short),
    AirExperiment("air-generalize", GeneralizeSettings, _generalize_steps, _generalize_render,
                  _generalize_headline, _generalize_short),
    AirExperiment("coverage", CoverageSettings, _coverage_steps, _coverage_render,
                  _coverage_headline, _coverage_short),
    AirExperiment("track", TrackSettings, _track_steps, _track_render, _track_headline,
                  _track_short),
    AirExperiment("perturb", PerturbExperimentSettings, _perturb_steps, _perturb_render,
                  _perturb_headline, _perturb_short),
)}


def run_air(runner: AirRunner, kind: str, settings: Any, wall_since: float) -> dict[str, Any]:
    """Run the session's experiment (`kind`, with its own `settings`) to its end, draw its
    figures and write summary.json (`wall_since`: time.monotonic() when the command
    started); returns the summary."""
    import time

    from host_learner.air.summary import air_summary, figures_dir
    from host_learner.report.summary import write_summary

    experiment = AIR_EXPERIMENTS[kind]
    result = experiment.steps(runner, settings)
    numbers = experiment.render(runner.session, runner.config, settings, result,
                                figures_dir(runner.session))
    return write_summary(runner.session, air_summary(runner.session, experiment.kind,
                                                     time.monotonic() - wall_since, **numbers))


def replay_air_session(session: Session, reporter: Reporter) -> Any:
    """`g2p replay` of an air session: its experiment's steps over the recorded runs alone,
    every map trained again and compared, every recorded step's numbers compared; returns
    a ReplayOutcome counting the runs matched."""
    from host_learner.replay import replay_steps
    from host_learner.run_sources import RecordedRuns

    if session.written_format < 2:
        raise SessionError(format_1_air(session, "replayed"))
    recorded = session.meta["config"]
    experiment = AIR_EXPERIMENTS.get(session.kind)
    if experiment is None:
        raise SessionError(f"{session.root} is a {session.kind} session, a kind this g2p does not "
                           "know how to replay (show and report read it)")
    settings = experiment.read_settings(recorded)
    recording = Recording(session)
    log = CheckingAirLog(session, recording)
    runner = AirRunner(session, AirConfig.from_dict(recorded), RecordedRuns(recording), log,
                       reporter)
    return replay_steps(session, reporter, lambda: experiment.steps(runner, settings),
                        lambda: log.checked_runs, unit="runs")
