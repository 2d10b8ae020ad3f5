"""Benchmark: inverse-map training (Levenberg–Marquardt) against scikit-learn's MLPRegressor.

The babbling set is SYNTHETIC, from a small deterministic plant defined here (no
simulator was available when this was written; the lead will switch it to the simulated
rig): two hinge joints driven by three pull-only tendons through a posture-dependent
2 × 3 moment-arm matrix with the paper's routing signs — M0 (hip −, knee +), M1 (hip +),
M2 (hip −, knee −) — with a first-order activation filter, damping, springs, gravity-like
terms, stiff joint limits and 12-bit angle encoders. It is fed 30,000 ticks (6.4 min) of
the paper's babbling (DESIGN §7) at 78 Hz, and the kinematics are taken exactly as for a
run log (5-point derivatives).

Rows (each timed REPEATS times, one seed per repeat, medians reported):
  lm_fit_30k            our InverseMap.fit with the paper's settings (MapConfig defaults);
  sklearn_mlp_default   MLPRegressor(hidden_layer_sizes=15, activation="logistic",
                        random_state=0), other settings default, fitted on the same
                        training split and scored on the same test split;
  lm_fit_to_peer_level  our fit stopped at the first epoch whose validation MSE is below
                        the peer's test MSE (context: what LM needs to match the peer);
  lm_refine_31.6k       one warm-started refinement on the babbling set plus one
                        1,600-sample attempt (20 cycles), nothing dropped.
Run directly (`python -m bench.bench_inverse_map`) or through the project's bench runner.
"""

from __future__ import annotations

import copy
import math
import statistics
import time
import warnings

import numpy as np
from sklearn.exceptions import ConvergenceWarning
from sklearn.neural_network import MLPRegressor
from threadpoolctl import threadpool_info

from host_learner.dataset import Accumulator
from host_learner.inverse_map import InverseMap, MapConfig, TrainingRecord, split_indices
from host_learner.kinematics import joint_kinematics
from host_learner.trajectory import JointRange, attempt_activations

RATE_HZ = 78.0
N_BABBLE = 30_000
SEEDS = (0, 1, 2)
REPEATS = len(SEEDS)
ATTEMPT_FEATURES = np.array([0.9, 0.5, 0.7, 1.0, 0.3, 0.6, 0.8, 0.4, 0.7, 0.5])

# --- the synthetic plant (SI units inside, degrees out) ---------------------------------
MIN_ACTIVATION = 0.15  #: babbling floor (the paper's minimum tension)
SUBSTEPS = 13  #: physics steps per 78 Hz tick, ≈ 0.99 ms each
TENDON_FORCE_N = 12.0  #: tendon tension at activation 1
ACTIVATION_TAU_S = 0.03  #: first-order activation-to-tension filter
MOMENT_ARM_M = (0.015, 0.012)  #: nominal moment arms at hip and knee
ROUTING = ((-1.0, 1.0, -1.0), (1.0, 0.0, -1.0))  #: moment-arm signs, rows hip/knee, columns M0..M2
INERTIA_KG_M2 = ((0.020, 0.006), (0.006, 0.008))  #: constant mass matrix
DAMPING_NMS = (0.06, 0.04)
STIFFNESS_NM = (0.25, 0.20)  #: passive springs towards 0 rad
GRAVITY_NM = (0.12, 0.05)  #: amplitude of the sin(q1), sin(q1 + q2) torques
LIMIT_RAD = (math.radians(55.0), math.radians(65.0))
LIMIT_STIFFNESS_NM, LIMIT_DAMPING_NMS = 30.0, 0.5
ENCODER_LSB_DEG = 360.0 / 4096


def babble(n_ticks: int, seed: int) -> np.ndarray:
    """The paper's babbling (n_ticks × 3): per motor, each tick jumps with probability
    1/RATE_HZ to a value uniform in [0.15, 1], else holds."""
    rng = np.random.default_rng(seed)
    jumps = rng.random((n_ticks, 3)) < 1.0 / RATE_HZ
    jumps[0] = True
    values = rng.uniform(MIN_ACTIVATION, 1.0, size=(n_ticks, 3))
    last_jump = np.maximum.accumulate(np.where(jumps, np.arange(n_ticks)[:, None], 0), axis=0)
    return np.take_along_axis(values, last_jump, axis=0)


def simulate_leg(activations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Hip and knee angles (degrees, 12-bit quantised) at the end of each 78 Hz tick of
    activations (N × 3, held over the tick), starting at rest at 0 rad."""
    dt = 1.0 / RATE_HZ / SUBSTEPS
    (m11, m12), (_, m22) = INERTIA_KG_M2
    det = m11 * m22 - m12 * m12
    inv11, inv12, inv22 = m22 / det, -m12 / det, m11 / det
    (s10, s11, s12), (s20, _, s22) = ROUTING
    filter_gain = dt / ACTIVATION_TAU_S
    q1 = q2 = v1 = v2 = 0.0
    u0, u1, u2 = (float(a) for a in activations[0])
    angles = np.empty((len(activations), 2))
    for tick, (a0, a1, a2) in enumerate(activations.tolist()):
        for _ in range(SUBSTEPS):
            u0 += filter_gain * (a0 - u0)
            u1 += filter_gain * (a1 - u1)
            u2 += filter_gain * (a2 - u2)
            f1 = TENDON_FORCE_N * MOMENT_ARM_M[0] * (1 + 0.3 * math.cos(q1))
            f2 = TENDON_FORCE_N * MOMENT_ARM_M[1] * (1 + 0.3 * math.cos(q2))
            t1 = f1 * (s10 * u0 + s11 * u1 + s12 * u2) - DAMPING_NMS[0] * v1 - STIFFNESS_NM[0] * q1
            t2 = f2 * (s20 * u0 + s22 * u2) - DAMPING_NMS[1] * v2 - STIFFNESS_NM[1] * q2
            t1 += -GRAVITY_NM[0] * math.sin(q1) + _limit_torque(q1, v1, LIMIT_RAD[0])
            t2 += -GRAVITY_NM[1] * math.sin(q1 + q2) + _limit_torque(q2, v2, LIMIT_RAD[1])
            v1 += dt * (inv11 * t1 + inv12 * t2)
            v2 += dt * (inv12 * t1 + inv22 * t2)
            q1 += dt * v1
            q2 += dt * v2
        angles[tick] = q1, q2
    quantised = np.round(np.degrees(angles) / ENCODER_LSB_DEG) * ENCODER_LSB_DEG
    return quantised[:, 0], quantised[:, 1]


def _limit_torque(q: float, v: float, limit: float) -> float:
    """Stiff, damped one-sided spring beyond ±limit rad (N m)."""
    if -limit <= q <= limit:
        return 0.0
    excess = q - math.copysign(limit, q)
    return -LIMIT_STIFFNESS_NM * excess - LIMIT_DAMPING_NMS * v


def leg_data(activations: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(kinematics N×6, activations N×3) of the synthetic leg driven by `activations`."""
    hip_deg, knee_deg = simulate_leg(activations)
    return joint_kinematics(hip_deg, knee_deg, RATE_HZ), activations


# --- the contenders ---------------------------------------------------------------------


def fit_ours(
    kin: np.ndarray, act: np.ndarray, seed: int, config: MapConfig
) -> tuple[InverseMap, TrainingRecord, float]:
    """(map, record, wall s) of our fit."""
    start = time.perf_counter()
    inverse_map, record = InverseMap.fit(kin, act, config=config, seed=seed)
    return inverse_map, record, time.perf_counter() - start


def fit_peer(kin: np.ndarray, act: np.ndarray, seed: int) -> tuple[float, int, float]:
    """(wall s, epochs, test MSE) of the peer on the split of `seed`."""
    train, _, test = split_indices(len(kin), MapConfig().split, seed)
    peer = MLPRegressor(hidden_layer_sizes=15, activation="logistic", random_state=0)
    start = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ConvergenceWarning)
        peer.fit(kin[train], act[train])
    wall = time.perf_counter() - start
    return wall, peer.n_iter_, float(np.mean((peer.predict(kin[test]) - act[test]) ** 2))


def row(case: str, times: list[float], **extra: object) -> dict:
    """One table row: timing statistics of `times` (s) plus `extra` fields."""
    return {
        "bench": "inverse_map",
        "case": case,
        "median_s": statistics.median(times),
        "min_s": min(times),
        "max_s": max(times),
        "n": len(times),
        **extra,
    }


def time_refinement(
    inverse_map: InverseMap, kin: np.ndarray, act: np.ndarray
) -> tuple[float, TrainingRecord]:
    """(wall s, record) of one warm-started refinement of a copy of `inverse_map` on the
    babbling set plus one attempt of the synthetic leg driven through the map (its
    activations clamped into the tension band, as the daemon applies them)."""
    joint_range = JointRange.from_angles(kin[:, 0], kin[:, 3])
    requested = attempt_activations(ATTEMPT_FEATURES, inverse_map, joint_range, RATE_HZ)
    attempt = np.clip(requested, MIN_ACTIVATION, 1.0)
    data = Accumulator(drop_fraction=0.0)
    data.add_babble(kin, act)
    data.add_attempt(*leg_data(attempt))
    warm = copy.deepcopy(inverse_map)
    start = time.perf_counter()
    record = warm.refine(data.kinematics, data.activations, seed=0)
    return time.perf_counter() - start, record


def run() -> list[dict]:
    """The four rows described in the module docstring."""
    kin, act = leg_data(babble(N_BABBLE, seed=0))
    config = MapConfig()
    fits = [fit_ours(kin, act, seed, config) for seed in SEEDS]
    peers = [fit_peer(kin, act, seed) for seed in SEEDS]
    ours_s = [wall for _, _, wall in fits]
    peer_s = [wall for wall, _, _ in peers]
    ours_mse = statistics.median(record.test_mse for _, record, _ in fits)
    peer_mse = statistics.median(mse for _, _, mse in peers)

    to_peer = []
    for seed, (_, record, _), (_, _, mse) in zip(SEEDS, fits, peers, strict=True):
        epoch = next((e for e, v in enumerate(record.val_mse_per_epoch) if v < mse), record.epochs)
        to_peer.append(fit_ours(kin, act, seed, MapConfig(max_epochs=epoch)))
    refinements = [time_refinement(fits[0][0], kin, act) for _ in range(REPEATS)]

    blas_threads = [pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"]
    return [
        row(
            "lm_fit_30k",
            ours_s,
            epochs=statistics.median(record.epochs for _, record, _ in fits),
            test_mse=ours_mse,
            per_seed_epochs=[record.epochs for _, record, _ in fits],
            per_seed_test_mse=[record.test_mse for _, record, _ in fits],
            per_seed_s=ours_s,
            torch_threads=config.torch_threads,
            speedup_vs_peer=statistics.median(peer_s) / statistics.median(ours_s),
            floor_met=ours_mse < peer_mse and statistics.median(ours_s) < statistics.median(peer_s),
            data="synthetic plant (bench_inverse_map.simulate_leg), 30,000 ticks",
        ),
        row(
            "sklearn_mlp_default",
            peer_s,
            epochs=statistics.median(n_iter for _, n_iter, _ in peers),
            test_mse=peer_mse,
            per_seed_epochs=[n_iter for _, n_iter, _ in peers],
            per_seed_test_mse=[mse for _, _, mse in peers],
            blas_threads=blas_threads[0] if blas_threads else None,
        ),
        row(
            "lm_fit_to_peer_level",
            [wall for _, _, wall in to_peer],
            epochs=statistics.median(record.epochs for _, record, _ in to_peer),
            test_mse=statistics.median(record.test_mse for _, record, _ in to_peer),
            per_seed_epochs=[record.epochs for _, record, _ in to_peer],
        ),
        row(
            "lm_refine_31.6k",
            [wall for wall, _ in refinements],
            epochs=refinements[0][1].epochs,
            test_mse=refinements[0][1].test_mse,
            n_samples=refinements[0][1].n_samples,
            drop_fraction=0.0,
        ),
    ]


if __name__ == "__main__":
    for result in run():
        print(result)
