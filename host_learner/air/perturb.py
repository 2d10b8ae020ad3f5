"""Robustness to perturbation (the paper's "Robustness to perturbation", Supplementary
Figs. 5 and 6): Task A's trajectory learned with 10 refinements, then independent runs of
its cycles in which the limb is struck once, just before a given cycle starts.

On a rig that offers the `perturbation` run option (the simulated one) each run asks for
its strike; on one that does not, the runs are the same and a person strikes the limb in
the announced window. Either way the analysis finds the strike in the recorded angles
(host_learner.air.poincare.detect_strike) and measures from there; a strike too weak to
find is timed by the tick requested, if there was a request.

Every draw comes from the experiment's seed: the Task A part is replicate 0 of
host_learner.air.task_a, and run i's strike (its tick within the window and its direction)
comes from the stream (STRIKE_KEY, i).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from host_learner.air import poincare
from host_learner.air.config import AIR_CYCLE
from host_learner.air.perturb_config import PerturbSettings, StrikePlan
from host_learner.air.runner import AirRunner
from host_learner.air.task_a import Replicate, replicate_seed, run_replicate
from host_learner.cycle_shape import N_SPOKES
from host_learner.seeds import generator
from host_learner.session import Session

STRIKE_KEY = 3  #: spawn key of the strikes (then the run's index)
CYCLE_SAMPLES = N_SPOKES * AIR_CYCLE.samples_per_segment  #: ticks of one planned cycle


def draw_strike(plan: StrikePlan, seed: int, index: int,
                cycle_samples: int = CYCLE_SAMPLES) -> dict[str, Any]:
    """Run `index`'s strike as the rig's `perturbation` option {tick, direction_deg, impulse_ns}."""
    rng = generator(seed, STRIKE_KEY, index)
    first, last = plan.window(cycle_samples)
    tick = int(rng.integers(first, last + 1))
    direction = plan.direction_deg + float(rng.uniform(-1, 1)) * plan.direction_spread_deg
    return {"tick": tick, "direction_deg": direction, "impulse_ns": plan.impulse_ns}


@dataclass
class StruckRun:
    """One struck run as the analysis sees it."""

    run_id: str
    requested: dict[str, Any] | None  #: the perturbation option sent (None: struck by hand)
    detected: poincare.DetectedStrike | None  #: None: the data show no strike
    deviation_deg: np.ndarray  #: per cycle, largest distance from the run's steady cycle, deg
    return_cycles: float | None  #: cycles from the strike until it stays within tolerance

    @property
    def strike_tick(self) -> int | None:
        """The strike's tick: as detected, else as requested (None if neither is known)."""
        if self.detected is not None:
            return self.detected.tick
        return None if self.requested is None else int(self.requested["tick"])

    def to_dict(self) -> dict[str, Any]:
        found = self.detected
        return {"run_id": self.run_id, "requested": self.requested,
                "detected_tick": None if found is None else found.tick,
                "detected_score": None if found is None else found.score,
                "deviation_deg": self.deviation_deg.tolist(), "return_cycles": self.return_cycles}


@dataclass
class PerturbResult:
    """The learned trajectory, every struck run, its angles and the stability analysis."""

    replicate: Replicate
    runs: list[StruckRun]
    angles_deg: np.ndarray  #: (R, ticks, 2) the struck runs' angles on the tick grid
    stability: poincare.Stability
    settings: PerturbSettings
    cycle_samples: int

    def summary(self) -> dict[str, Any]:
        """The headline numbers, then every run's."""
        settings = self.settings
        returned = np.array([r.return_cycles for r in self.runs if r.return_cycles is not None])
        errors = np.array([r.detected.tick - r.requested["tick"] for r in self.runs
                           if r.requested is not None and r.detected is not None], dtype=int)
        # before the strike: from cycle 5 (the paper drops the first 4, the start's transient)
        # to the cycle before the one the strike ends
        quiet = slice(4, settings.strike.cycle - 2)
        pre = [float(r.deviation_deg[quiet].max()) for r in self.runs] \
            if settings.strike.cycle > 6 else []
        peak = np.array([r.deviation_deg[settings.strike.cycle - 2:].max() for r in self.runs])
        after = np.array([r.deviation_deg[settings.strike.cycle - 1:] for r in self.runs])
        rep = self.replicate
        return {
            "settings": settings.to_dict(),
            "cycle_samples": self.cycle_samples,
            "strike_window_ticks": list(settings.strike.window(self.cycle_samples)),
            "features": rep.features,
            "refinement_mse_deg2": rep.mse_deg2,
            "refinement_epochs": rep.epochs,
            **return_times(self.runs),
            "max_return_cycles": float(returned.max()) if len(returned) else None,
            "tolerance_deg": settings.tolerance_deg,
            "median_pre_strike_deviation_deg": float(np.median(pre)) if pre else None,
            "median_peak_deviation_deg": float(np.median(peak)),
            "median_deviation_from_struck_cycle_deg": np.median(after, axis=0).tolist(),
            "runs_strike_detected": sum(r.detected is not None for r in self.runs),
            "detected_minus_requested_ticks": errors.tolist(),
            "max_detection_error_ticks": int(np.abs(errors).max()) if len(errors) else None,
            "stability": self.stability.summary(),
            "paper": {"max_multiplier_below": 1.0, "return_cycles": 1.0, "runs": 50,
                      "window_cycles": [12, 20]},
            "run_results": [r.to_dict() for r in self.runs],
        }


def return_times(runs: list[StruckRun]) -> dict[str, Any]:
    """How many struck runs there were and came back, each one's return time (cycles, None
    if it did not return) and the median of those that did."""
    back = [r.return_cycles for r in runs]
    returned = [b for b in back if b is not None]
    return {"runs": len(runs), "runs_returned": len(returned), "return_cycles": back,
            "median_return_cycles": float(np.median(returned)) if returned else None}


def analyse_session(session: Session, settings: PerturbSettings
                    ) -> tuple[list[StruckRun], poincare.Stability]:
    """The analysis rerun over a perturb session's struck runs as stored (every one there
    is, so a session stopped part-way is analysed as far as it went), with `settings`'
    window, tolerance and bootstrap; each run's requested strike as it was sent."""
    sent = {e["run_id"]: e["options"] for e in session.events() if e["kind"] == "air_run"}
    ids = [run_id for run_id in run_ids(session.name, settings.runs) if run_id in sent]
    if len(ids) < 2:
        raise poincare.StabilityError(f"{session.root} holds {len(ids)} struck run(s): the "
                                      "analysis needs 2 at least")
    requested = [sent[run_id].get("perturbation") for run_id in ids]
    return analyse(load_angles(session, ids), ids, requested, settings)


def run_ids(session_name: str, runs: int) -> list[str]:
    """The struck runs' ids: `<session>-p01` … (the Task A part is `<session>-r00-…`)."""
    return [f"{session_name}-p{i:02d}" for i in range(1, runs + 1)]


def run_perturb(runner: AirRunner, seed: int, settings: PerturbSettings) -> PerturbResult:
    """Babble, refine Task A's map `settings.refinements` times, then the struck runs; analyse."""
    replicate = run_replicate(runner, 0, replicate_seed(seed, 0), settings.refinements)
    offered = "perturbation" in runner.session.meta["hello"].get("features", {})
    first, last = settings.strike.window(CYCLE_SAMPLES)
    rate = runner.config.rate_hz
    if not offered:
        runner.note(f"the rig has no perturbation option: strike the limb by hand between "
                    f"{first / rate:.2f} s and {(last + 1) / rate:.2f} s into each run")
        runner.strike_by_hand((first / rate, (last + 1) / rate))
    requested: list[dict[str, Any] | None] = []
    ids = run_ids(runner.session.name, settings.runs)
    for i in runner.steps("strikes", settings.runs):
        strike = draw_strike(settings.strike, seed, i) if offered else None
        run_id = ids[i - 1]
        runner.execute(run_id, replicate.kinematics, replicate.inverse_map,
                       {"perturbation": strike} if strike is not None else None)
        requested.append(strike)
    runner.strike_by_hand(None)
    angles = load_angles(runner.session, ids)
    runs, stability = analyse(angles, ids, requested, settings)
    for run in runs:
        runner.record(f"struck run {run.run_id}", **run.to_dict())
    return PerturbResult(replicate, runs, angles, stability, settings, CYCLE_SAMPLES)


def load_angles(session: Session, ids: list[str]) -> np.ndarray:
    """(R, ticks, 2) joint angles of stored runs on the tick grid, degrees; runs of different
    lengths or rates are refused (poincare.StabilityError)."""
    from host_learner.dataset import kinematics_and_activations_from_log

    angles, rates = [], []
    for run_id in ids:
        columns, summary = session.load_run(run_id)
        rate = float(summary.get("timing", {}).get("target_rate_hz")
                     or session.meta["config"].get("rate_hz", 78.0))
        kin, _ = kinematics_and_activations_from_log(columns, rate, lag_ticks=0)
        angles.append(kin[:, [0, 3]])
        rates.append(rate)
    return poincare.stack_runs(angles, rates, ids)


def analyse(angles: np.ndarray, ids: list[str], requested: list[dict[str, Any] | None],
            settings: PerturbSettings,
            cycle_samples: int = CYCLE_SAMPLES) -> tuple[list[StruckRun], poincare.Stability]:
    """Find each run's strike, its return time, and the multipliers over all runs. A strike
    the detector cannot find is timed by the requested tick (and, struck by hand, has no
    return time)."""
    first, last = settings.strike.window(cycle_samples)
    # search a cycle either side of the announced window: a hand strike may be late or early
    search = (max(1, first - cycle_samples), min(angles.shape[1] - 1, last + cycle_samples))
    runs = []
    for run_id, run, asked in zip(ids, angles, requested, strict=True):
        found: poincare.DetectedStrike | None
        try:
            found = poincare.detect_strike(run, cycle_samples, search)
        except poincare.StabilityError:
            found = None  # too weak to stand out of the noise: timed by the request, if any
        deviation = poincare.cycle_deviation(run, cycle_samples, settings.analysis_window)
        struck = StruckRun(run_id, asked, found, deviation, None)
        if struck.strike_tick is not None:
            struck.return_cycles = poincare.cycles_to_return(deviation, cycle_samples,
                                                             struck.strike_tick,
                                                             settings.tolerance_deg)
        runs.append(struck)
    stability = poincare.analyse(angles, cycle_samples, settings.analysis_window,
                                 bootstrap=settings.bootstrap)
    return runs, stability
