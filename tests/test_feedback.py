"""The controller of a feedback run (pi_controller/feedback.py) and the loop running it: the
map evaluated in numpy, the PID on the delayed angles, the wind-up clamp, every refusal of a
bad option naming its field, a non-finite value faulting the run with outputs idle."""

from __future__ import annotations

import math
import queue
import threading
from typing import Any

import numpy as np
import pytest

from pi_controller.clock import VirtualClock
from pi_controller.config import RunLimits
from pi_controller.errors import RigFault
from pi_controller.feedback import Controller, parse_feedback, with_feedback
from pi_controller.loop import run_loop
from pi_controller.rigs.fake import FakeParams, FakeRig
from pi_controller.run_plan import plan_run
from pi_controller.safety import SafetyGuard, SafetyLimits
from protocol.columns import FEEDBACK_COLUMNS, FLAG_FAULT, empty_rows
from protocol.errors import ErrorCode, ProtocolError
from protocol.limits import FEEDBACK_INTEGRAL_LIMIT_DEG
from tests.feedback_option import RATE_HZ, desired_rows, feedback_option, map_arrays, open_loop

BAND = (0.15, 1.0)


def checked(n: int = 50, **settings: Any):
    return parse_feedback(feedback_option(n, **settings), n, SafetyLimits())


def test_the_map_is_the_exported_formula() -> None:
    fb = checked(p=0, i=0, d=0)
    np.testing.assert_allclose(fb.weights.evaluate(fb.desired), open_loop(50), atol=0)
    controller = Controller(fb, RATE_HZ, (0.0, 1.0))
    for k in range(5):  # no gains: the map of the desired row, folded into two products
        out, clamped = controller.tick(k, 0.0, 0.0)
        np.testing.assert_allclose(out, open_loop(50)[k], rtol=1e-12)
        assert not clamped


def test_pid_adjusts_the_angle_inputs_only() -> None:
    fb = checked(p=2.0, i=3.0, d=0.5)
    controller = Controller(fb, RATE_HZ, (0.0, 1.0))
    dt = 1 / RATE_HZ
    errors = [(1.0, -2.0), (1.5, -1.0)]
    integral = [0.0, 0.0]
    for k, (e_hip, e_knee) in enumerate(errors):
        row = fb.desired[k]
        controller.tick(k, row[0] - e_hip, row[3] - e_knee)
        x = row.copy()
        for j, (col, e) in enumerate(((0, e_hip), (3, e_knee))):
            integral[j] += e * dt
            de = 0.0 if k == 0 else (e - errors[k - 1][j]) / dt
            x[col] += 2.0 * e + 3.0 * integral[j] + 0.5 * de
        np.testing.assert_allclose(controller.request, fb.weights.evaluate(x[None])[0], rtol=1e-12)
        assert controller.columns == (row[0], row[3], row[0] - e_hip, row[3] - e_knee)


def test_the_delay_holds_the_reading_back() -> None:
    fb = checked(delay_ticks=3)
    controller = Controller(fb, RATE_HZ, BAND)
    readings = [(float(k), float(-k)) for k in range(6)]
    for k, (hip, knee) in enumerate(readings):
        controller.tick(k, hip, knee)
        if k < 3:  # nothing has arrived yet: open loop, the used angles NaN
            assert math.isnan(controller.columns[2]) and math.isnan(controller.columns[3])
            np.testing.assert_allclose(controller.request, fb.weights.evaluate(fb.desired[k:k + 1])[0])
        else:
            assert controller.columns[2:] == readings[k - 3]


def test_the_integral_is_clamped() -> None:
    fb = checked(n=400, p=0.0, i=5.0, d=0.0)
    controller = Controller(fb, RATE_HZ, BAND)
    for k in range(400):  # a constant 10° error for 5 s: ∫e would reach 50 deg·s
        controller.tick(k, float(fb.desired[k, 0]) - 10.0, float(fb.desired[k, 3]))
    x = fb.desired[399].copy()
    x[0] += FEEDBACK_INTEGRAL_LIMIT_DEG
    np.testing.assert_allclose(controller.request, fb.weights.evaluate(x[None])[0], rtol=1e-12)


def test_a_non_finite_reading_is_a_fault() -> None:
    controller = Controller(checked(), RATE_HZ, BAND)
    with pytest.raises(RigFault) as fault:
        controller.tick(0, math.nan, 10.0)
    assert fault.value.code == "feedback_nonfinite"


def _option_with(change: dict[str, Any], n: int = 20) -> dict[str, Any]:
    option = feedback_option(n)
    for path, value in change.items():
        *parents, leaf = path.split(".")
        target = option
        for part in parents:
            target = target[part]
        if value is None:
            del target[leaf]
        else:
            target[leaf] = value
    return option


BAD = {
    "not-a-map": ([1, 2], "feedback"),
    "unknown-key": ({"gain": 1}, "feedback.gain"),
    "map-missing": ({"map": None}, "feedback.map"),
    "desired-missing": ({"desired": None}, "feedback.desired"),
    "array-missing": ({"map.y_max": None}, "feedback.map.y_max"),
    "array-unknown": ({"map.w3": np.zeros(3)}, "feedback.map.w3"),
    "w1-width": ({"map.w1": np.zeros((4, 6))}, "feedback.map.w1"),
    "w2-inconsistent": ({"map.w2": np.zeros((3, 4))}, "feedback.map.w2"),
    "outputs": ({"map.w2": np.zeros((2, 5))}, "feedback.map.w2"),
    "inputs": ({"map.x_min": np.zeros(5)}, "feedback.map.x_min"),
    "nan-weight": ({"map.w1": np.full((4, 7), np.nan)}, "feedback.map.w1"),
    "inf-scaler": ({"map.y_min": np.array([0.0, np.inf, 0.0])}, "feedback.map.y_min"),
    "flat-range": ({"map.x_max": map_arrays()["x_min"]}, "feedback.map.x_max"),
    "non-finite-output": ({"map.y_min": np.full(3, -1e308), "map.y_max": np.full(3, 1e308)},
                          "feedback.map"),
    "not-an-array": ({"map.w1": [[0.0] * 7] * 4}, "feedback.map.w1"),
    "desired-rows": ({"desired": desired_rows(19)}, "feedback.desired"),
    "desired-width": ({"desired": np.zeros((20, 4))}, "feedback.desired"),
    "desired-nan": ({"desired": np.full((20, 6), np.nan)}, "feedback.desired"),
    "outside-limits": ({"desired": desired_rows(20) + [200, 0, 0, 0, 0, 0]}, "feedback.desired"),
    "p-negative": ({"p": -1.0}, "feedback.p"),
    "i-too-big": ({"i": 1e4}, "feedback.i"),
    "d-nan": ({"d": math.nan}, "feedback.d"),
    "p-bool": ({"p": True}, "feedback.p"),
    "delay-negative": ({"delay_ticks": -1}, "feedback.delay_ticks"),
    "delay-float": ({"delay_ticks": 2.0}, "feedback.delay_ticks"),
    "delay-too-long": ({"delay_ticks": 10**6}, "feedback.delay_ticks"),
}


def bad_option(case: str) -> tuple[Any, str]:
    """(options.feedback, the field its refusal names) of a BAD case, for a 20-tick run."""
    change, field = BAD[case]
    return (change if not isinstance(change, dict) or "gain" in change else _option_with(change)), field


@pytest.mark.parametrize("case", sorted(BAD))
def test_a_bad_option_is_refused_naming_its_field(case: str) -> None:
    option, field = bad_option(case)
    body = {"run_id": "fb", "activations": np.full((20, 3), 0.5), "options": {"feedback": option}}
    caps = with_feedback(FakeRig(FakeParams()).capabilities())
    with pytest.raises(ProtocolError) as refused:
        plan_run(body, RunLimits(), caps, SafetyLimits())
    assert refused.value.code == ErrorCode.BAD_OPTION
    assert refused.value.details == {"option": "feedback", "field": field}
    assert str(refused.value).startswith(f"options.{field}") and "\n" not in str(refused.value)


def _run(option: dict[str, Any], n: int, rig: FakeRig | None = None):
    body = {"run_id": "fb-loop", "activations": open_loop(n), "options": {"feedback": option}}
    rig = rig or FakeRig(FakeParams())
    plan = plan_run(body, RunLimits(), with_feedback(rig.capabilities()), SafetyLimits())
    rig.begin_run(plan.run_id, plan.applied, plan.options, plan.rate_hz)
    rows, q = empty_rows(n), queue.SimpleQueue()
    result = run_loop(rig, VirtualClock(), plan, rows, q, threading.Event(), SafetyGuard(SafetyLimits()))
    return result, rows, plan, rig


def test_the_loop_commands_the_controller_and_logs_it() -> None:
    n = 300
    result, rows, plan, _ = _run(feedback_option(n, delay_ticks=2), n)
    assert result.state == "complete" and result.n_rows == n
    np.testing.assert_array_equal(rows["des_hip_deg"], desired_rows(n)[:, 0])
    np.testing.assert_array_equal(rows["des_knee_deg"], desired_rows(n)[:, 3])
    np.testing.assert_array_equal(rows["fb_hip_deg"][2:], rows["hip_deg"][:-2])
    assert np.isnan(rows["fb_knee_deg"][:2]).all()
    req = np.stack([rows[f"req_m{m}"] for m in range(3)], 1)
    act = np.stack([rows[f"act_m{m}"] for m in range(3)], 1)
    np.testing.assert_array_equal(act, np.clip(req, 0.15, 1.0))
    assert not np.array_equal(req[2:], open_loop(n)[2:])  # the feedback changed the commands
    assert plan.options["feedback"]["delay_ticks"] == 2 and len(plan.options["feedback"]["sha256"]) == 64


def test_an_open_loop_run_logs_nan_feedback_columns() -> None:
    rig = FakeRig(FakeParams())
    body = {"run_id": "ol", "activations": np.full((5, 3), 0.5)}
    plan = plan_run(body, RunLimits(), rig.capabilities(), SafetyLimits())
    rig.begin_run(plan.run_id, plan.applied, plan.options, plan.rate_hz)
    rows = empty_rows(5)
    run_loop(rig, VirtualClock(), plan, rows, queue.SimpleQueue(), threading.Event(),
             SafetyGuard(SafetyLimits()))
    for name in FEEDBACK_COLUMNS:
        assert np.isnan(rows[name]).all()


class NanKnee(FakeRig):
    """A fake rig whose knee reads NaN from tick 10 (unflagged)."""

    def read(self):  # type: ignore[no-untyped-def]
        sample = super().read()
        if self._tick > 10:
            return type(sample)(sample.hip_deg, math.nan, sample.treadmill_mm, sample.power_w,
                                sample.energy_j, sample.flags)
        return sample


def test_a_non_finite_value_in_the_run_faults_it_with_outputs_idle() -> None:
    rig = NanKnee(FakeParams())
    result, rows, _, rig = _run(feedback_option(40), 40, rig)
    assert result.state == "faulted" and result.fault_code == "feedback_nonfinite"
    last = rows[result.n_rows - 1]
    assert last["flags"] & FLAG_FAULT and math.isnan(last["duty_m0"])
    assert last["act_m0"] == 0.15
    np.testing.assert_array_equal(rig.duties, np.full(3, 0.15))  # idle tension
