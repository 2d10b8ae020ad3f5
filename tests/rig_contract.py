"""One contract suite for every rig (fake, hardware over device fakes, sim, replay).

Subclass `RigContract` in a test module and provide a `rig` fixture that yields a
fresh rig (and closes it afterwards).
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from pi_controller.config import RunLimits
from pi_controller.feedback import Controller, with_feedback
from pi_controller.rig import Rig, RigCapabilities, Sample
from pi_controller.run_plan import RunPlan, plan_run
from pi_controller.safety import SafetyLimits
from protocol.errors import ErrorCode, ProtocolError
from tests.feedback_option import desired_rows, feedback_option, open_loop

RATE_HZ = 78.0

#: Run limits wider than any rig's, so that a plan checks the rig's own range and features.
WIDE_LIMITS = RunLimits(min_rate_hz=1e-3, max_rate_hz=1e6)


def babble(n: int, seed: int = 0) -> np.ndarray:
    """A short clamped babble (activations in [0.15, 1])."""
    rng = np.random.default_rng(seed)
    return rng.uniform(0.15, 1.0, size=(n, 3))


def plan_on(rig: Rig, rate_hz: float = RATE_HZ, options: dict | None = None) -> RunPlan:
    """The daemon's plan of a short babble on `rig` (ProtocolError if it is refused)."""
    body = {"run_id": "contract-plan", "activations": babble(5), "rate_hz": rate_hz,
            "options": options or {}}
    return plan_run(body, WIDE_LIMITS, rig.capabilities(), SafetyLimits())


#: The contract's feedback run: its length and injected delay, ticks.
FEEDBACK_TICKS, FEEDBACK_DELAY = 60, 2


def feedback_run_body() -> dict:
    """The start_run body of the contract's feedback run (tests/feedback_option.py's map and
    ellipse); a replay rig's recording holds it under the run_id `feedback`."""
    return {"run_id": "feedback", "activations": open_loop(FEEDBACK_TICKS), "rate_hz": RATE_HZ,
            "options": {"feedback": feedback_option(FEEDBACK_TICKS, delay_ticks=FEEDBACK_DELAY)}}


def run_ticks(rig: Rig, activations: np.ndarray, run_id: str = "contract-1",
              options: dict | None = None) -> list[Sample]:
    """One run as the daemon's loop does it: read, then drive, each tick; idle at the end."""
    rig.begin_run(run_id, activations, options or {}, RATE_HZ)
    samples = []
    for row in activations:
        samples.append(rig.read())
        rig.drive(row)
    rig.idle(0.15)
    rig.end_run()
    return samples


class RigContract:
    """The behaviour every rig promises the daemon."""

    def test_capabilities_describe_the_rig(self, rig: Rig) -> None:
        caps = rig.capabilities()
        assert isinstance(caps, RigCapabilities)
        assert caps.name and isinstance(caps.name, str)
        json.dumps(caps.config, sort_keys=True)  # hashable into hello: plain data only
        assert 0 < caps.min_rate_hz <= RATE_HZ <= caps.max_rate_hz
        for spec in caps.features.values():
            assert spec.kind in {"str", "float", "int", "bool", "map"}

    def test_a_run_yields_samples_in_units(self, rig: Rig) -> None:
        samples = run_ticks(rig, babble(40))
        assert len(samples) == 40
        for s in samples:
            assert -180.0 <= s.hip_deg <= 180.0
            assert -180.0 <= s.knee_deg <= 180.0
            assert math.isfinite(s.treadmill_mm)
            assert len(s.power_w) == 3 and len(s.energy_j) == 3
            assert all(p >= 0 and math.isfinite(p) for p in s.power_w)
            assert all(e >= 0 and math.isfinite(e) for e in s.energy_j)
            assert isinstance(s.flags, int)
        # the belt position is counted from the start of the run
        assert abs(samples[0].treadmill_mm) < 5.0

    def test_drive_returns_the_duties_written(self, rig: Rig) -> None:
        acts = babble(5, seed=1)
        rig.begin_run("contract-duty", acts, {}, RATE_HZ)
        for row in acts:
            rig.read()
            duty = rig.drive(row)
            # An array, as Rig.drive promises: the loop unpacks it with tolist().
            assert isinstance(duty, np.ndarray) and duty.shape == (3,)
            assert np.all((duty >= 0.0) & (duty <= 1.0))
        rig.idle(0.15)
        rig.end_run()

    def test_outputs_respond_to_activation(self, rig: Rig) -> None:
        low = run_ticks(rig, np.full((60, 3), 0.15), "contract-low")
        high = np.tile([0.15, 1.0, 0.15], (60, 1))
        moved = run_ticks(rig, high, "contract-high")
        assert abs(moved[-1].hip_deg - low[-1].hip_deg) > 1.0

    def test_runs_follow_each_other(self, rig: Rig) -> None:
        first = run_ticks(rig, babble(10), "contract-a")
        second = run_ticks(rig, babble(10), "contract-b")
        assert len(first) == len(second) == 10

    def test_a_rate_it_cannot_honour_is_refused_by_the_plan(self, rig: Rig) -> None:
        caps = rig.capabilities()
        with pytest.raises(ProtocolError) as info:
            plan_on(rig, caps.max_rate_hz * 10)
        assert info.value.code == ErrorCode.BAD_RATE
        assert info.value.details["max_rate_hz"] == caps.max_rate_hz

    def test_an_unknown_option_is_refused_by_the_plan(self, rig: Rig) -> None:
        with pytest.raises(ProtocolError) as info:
            plan_on(rig, options={"no_such_feature": 1})
        assert info.value.code == ErrorCode.UNSUPPORTED_FEATURE
        assert info.value.details["option"] == "no_such_feature"

    def test_a_feedback_run_is_driven_by_its_controller(self, rig: Rig) -> None:
        """As the daemon runs one: planned against the rig's features and the loop's own,
        begun with the journaled option, each tick read, then the controller's command
        (from the reading FEEDBACK_DELAY ticks old) driven."""
        plan = plan_run(feedback_run_body(), WIDE_LIMITS, with_feedback(rig.capabilities()),
                        SafetyLimits())
        assert plan.feedback is not None and plan.options["feedback"]["delay_ticks"] == FEEDBACK_DELAY
        control = Controller(plan.feedback, RATE_HZ, (0.15, 1.0))
        rig.begin_run("contract-feedback", plan.applied, plan.options, RATE_HZ)
        angles, commands, used = [], [], []
        for k in range(plan.n_ticks):
            sample = rig.read()
            angles.append((sample.hip_deg, sample.knee_deg))
            applied, _ = control.tick(k, sample.hip_deg, sample.knee_deg)
            duty = rig.drive(applied)
            assert np.all((duty >= 0.0) & (duty <= 1.0))
            commands.append(control.request)
            used.append(control.columns)
        rig.idle(0.15)
        rig.end_run()
        columns = np.array(used)
        np.testing.assert_array_equal(columns[:, :2], desired_rows(FEEDBACK_TICKS)[:, [0, 3]])
        assert np.isnan(columns[:FEEDBACK_DELAY, 2:]).all()
        np.testing.assert_array_equal(columns[FEEDBACK_DELAY:, 2:], np.array(angles)[:-FEEDBACK_DELAY])
        # open loop for the first FEEDBACK_DELAY ticks, then corrected by the readings
        commands_array = np.array(commands)
        np.testing.assert_allclose(commands_array[:FEEDBACK_DELAY], open_loop(FEEDBACK_DELAY),
                                   rtol=0, atol=1e-12)
        assert np.abs(commands_array[FEEDBACK_DELAY:] - plan.requested[FEEDBACK_DELAY:]).max() > 1e-3

    def test_close_twice_and_context_manager(self, rig: Rig) -> None:
        with rig as entered:
            assert entered is rig
        rig.close()
