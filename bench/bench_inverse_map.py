"""Benchmark: inverse-map training (Levenberg–Marquardt) against scikit-learn's MLPRegressor.

Data: 30,000 ticks (≈ 385 s) of the paper's babbling (`host_learner.babble`, seeded) run
through the simulated rig (`SimRig`, `air` scene) in-process, the way the daemon's loop
drives a rig (read, then drive the tick's activation); the log columns are built as the
daemon writes them (t_start_s = tick / 78 Hz, hip_deg, knee_deg, act_m0..2 = the applied,
i.e. clipped, activations) and the kinematics taken with
`host_learner.dataset.kinematics_and_activations_from_log`, exactly as for a real run log.
The simulated log is cached in the temp directory, keyed by everything it depends on
(babble and rig seeds, length, rate, scene, SimParams, MuJoCo version), so repeated runs
do not re-simulate.

Rows (timed cases run side by side: for each seed our fits and the peer in turn, so load
on the shared machine hits all of them alike; medians over the seeds):
  lm_fit_30k            our InverseMap.fit, MapConfig defaults (the Gauss–Newton matrix
                        from MapConfig.curvature_samples training samples per epoch);
                        floor: at most FIT_FLOOR × the peer's time (medians) at a lower
                        test MSE than the peer's on every seed;
  lm_fit_30k_exact      the same with curvature_samples=None (every training sample, plain
                        LM); floor: at most EXACT_FLOOR × the peer's time, likewise;
  lm_fit_30k_trainlm    the default fit with MATLAB trainlm's damping and early stopping
                        (map_config.TRAINLM_SETTINGS), no floor: what the defaults gain;
  sklearn_mlp_default   MLPRegressor(hidden_layer_sizes=15, activation="logistic",
                        random_state=0), other settings default, fitted on the same
                        training split and scored on the same test split;
  lm_fit_to_peer_level  our fit stopped at the first epoch whose validation MSE is below
                        the peer's test MSE (what LM needs to match the peer);
  lm_refine_31.6k       one warm-started refinement of the seed-0 map on the babbling set
                        plus one 1,600-sample attempt (20 cycles) driven on the simulated
                        rig through that map, nothing dropped;
  lm_epochs_2_threads   a fixed 15-epoch budget at torch_threads 2 against 1 (ms/epoch),
                        and whether 2 threads reproduce bit for bit.
Run directly (`python -m bench.bench_inverse_map`) or through the project's bench runner.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import os
import platform
import statistics
import tempfile
import time
import warnings
from pathlib import Path

import mujoco
import numpy as np
import torch
from sklearn.exceptions import ConvergenceWarning
from sklearn.neural_network import MLPRegressor
from threadpoolctl import threadpool_info

from bench.common import row
from host_learner.babble import babble_sequence
from host_learner.dataset import Accumulator, kinematics_and_activations_from_log
from host_learner.inverse_map import InverseMap, MapConfig, TrainingRecord, split_indices
from host_learner.map_config import DEFAULT_LAG_TICKS, TRAINLM_SETTINGS
from host_learner.trajectory import JointRange, attempt_activations
from pi_controller.config import RunLimits
from protocol.columns import APPLIED
from sim_bridge.sim_rig import SimRig

BENCH = "inverse_map"
RATE_HZ = 78.0
N_BABBLE = 30_000
BABBLE_SEED = 0
RIG_SEED = 0
SCENE = "air"
ACTIVATION_BAND = (RunLimits.activation_min, RunLimits.activation_max)  #: the daemon's clamp
BABBLE_RUN_ID = "bench-babble"  #: names the rig's noise stream
SEEDS = (0, 1, 2)
LAG_TICKS = DEFAULT_LAG_TICKS  #: pairing of every training set here, as in a session
ATTEMPT_FEATURES = np.array([0.9, 0.5, 0.7, 1.0, 0.3, 0.6, 0.8, 0.4, 0.7, 0.5])
THREAD_PROBE_EPOCHS = 15
FIT_FLOOR = 0.4  #: the default fit's time over the peer's, at most (issue #19 §4)
EXACT_FLOOR = 1.5  #: exact LM's time over the peer's, at most
CACHE_FORMAT = 1  #: bump when the recorded log's meaning changes


# --- data from the simulated rig --------------------------------------------------------


def record_on_sim(rig: SimRig, requested: np.ndarray, run_id: str) -> dict[str, np.ndarray]:
    """Run `requested` activations (N × 3) on the rig as the daemon's loop does and return
    the log columns the learner reads (t_start_s, hip_deg, knee_deg, act_m0..2)."""
    applied = np.clip(requested, *ACTIVATION_BAND)
    hip, knee = np.empty(len(applied)), np.empty(len(applied))
    rig.begin_run(run_id, applied, {"scene": SCENE}, RATE_HZ)
    for tick, activation in enumerate(applied):
        sample = rig.read()
        hip[tick], knee[tick] = sample.hip_deg, sample.knee_deg
        rig.drive(activation)
    rig.idle(ACTIVATION_BAND[0])
    rig.end_run()
    columns = {"t_start_s": np.arange(len(applied)) / RATE_HZ, "hip_deg": hip, "knee_deg": knee}
    columns.update({name: applied[:, m] for m, name in enumerate(APPLIED)})
    return columns


def _cache_path(rig: SimRig) -> Path:
    key = {
        "format": CACHE_FORMAT,
        "n_ticks": N_BABBLE,
        "babble_seed": BABBLE_SEED,
        "rig_seed": RIG_SEED,
        "run_id": BABBLE_RUN_ID,
        "rate_hz": RATE_HZ,
        "scene": SCENE,
        "band": ACTIVATION_BAND,
        "params": dataclasses.asdict(rig.params),
        "mujoco": mujoco.__version__,
    }
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]
    return Path(tempfile.gettempdir()) / f"g2p-bench-inverse-map-{digest}.npz"


def babble_log(rig: SimRig) -> tuple[dict[str, np.ndarray], bool]:
    """(log columns of the 30,000-tick babble on the simulated rig, whether it was cached)."""
    path = _cache_path(rig)
    if path.is_file():
        with np.load(path) as archive:
            return {name: archive[name] for name in archive.files}, True
    rng = np.random.default_rng(BABBLE_SEED)
    babble = babble_sequence(rng, duration_s=N_BABBLE / RATE_HZ, rate_hz=RATE_HZ)
    columns = record_on_sim(rig, babble, BABBLE_RUN_ID)
    partial = path.with_name(f"{path.stem}.{os.getpid()}.tmp.npz")
    np.savez(partial, **columns)
    partial.replace(path)  # atomic: a concurrent run never reads a half-written file
    return columns, False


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


def refinement_data(
    inverse_map: InverseMap, kin: np.ndarray, act: np.ndarray, rig: SimRig
) -> tuple[np.ndarray, np.ndarray]:
    """The babbling set plus one attempt driven on the simulated rig through the map
    (requested activations clamped into the tension band, as the daemon applies them)."""
    joint_range = JointRange.from_angles(kin[:, 0], kin[:, 3])
    requested = attempt_activations(ATTEMPT_FEATURES, inverse_map, joint_range, RATE_HZ)
    attempt = kinematics_and_activations_from_log(record_on_sim(rig, requested, "bench-attempt"), RATE_HZ,
                                                 lag_ticks=LAG_TICKS)
    data = Accumulator(drop_fraction=0.0)
    data.add_babble(kin, act)
    data.add_attempt(*attempt)
    return data.kinematics, data.activations


def time_refinement(
    inverse_map: InverseMap, kin: np.ndarray, act: np.ndarray
) -> tuple[float, TrainingRecord]:
    """(wall s, record) of one warm-started refinement of a copy of `inverse_map`."""
    warm = copy.deepcopy(inverse_map)
    start = time.perf_counter()
    record = warm.refine(kin, act, seed=0)
    return time.perf_counter() - start, record


def thread_probe(kin: np.ndarray, act: np.ndarray) -> dict[str, object]:
    """ms/epoch over THREAD_PROBE_EPOCHS epochs at 1 and 2 torch threads (alternating, three
    times each) and whether the weights agree bit for bit between repeats and counts."""
    times: dict[int, list[float]] = {1: [], 2: []}
    weights: dict[int, list[torch.Tensor]] = {1: [], 2: []}
    for _ in range(3):
        for threads in times:
            config = MapConfig(
                max_epochs=THREAD_PROBE_EPOCHS, max_fail=THREAD_PROBE_EPOCHS, torch_threads=threads
            )
            fitted, record, wall = fit_ours(kin, act, 0, config)
            times[threads].append(1e3 * wall / max(record.epochs, 1))
            weights[threads].append(torch.cat([fitted.w1.flatten(), fitted.w2.flatten()]))
    return {
        "times_s": [t / 1e3 * THREAD_PROBE_EPOCHS for t in times[2]],
        "ms_per_epoch_1_thread": statistics.median(times[1]),
        "ms_per_epoch_2_threads": statistics.median(times[2]),
        "reproducible_at_2_threads": all(torch.equal(w, weights[2][0]) for w in weights[2]),
        "same_weights_as_1_thread": torch.equal(weights[1][0], weights[2][0]),
    }


def machine_note(load_start: tuple[float, float, float]) -> dict[str, object]:
    """Where and under what load the numbers were taken."""
    blas = [pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"]
    return {
        "cpus": os.cpu_count(),
        "processor": platform.processor() or platform.machine(),
        "load_avg_1min_start": round(load_start[0], 2),
        "load_avg_1min_end": round(os.getloadavg()[0], 2),
        "sklearn_blas_threads": blas[0] if blas else None,
        "torch": torch.__version__,
    }


def run() -> list[dict]:
    """The rows described in the module docstring."""
    load_start = os.getloadavg()
    rig = SimRig.from_config({"scene": SCENE}, seed=RIG_SEED)
    log, cached = babble_log(rig)
    kin, act = kinematics_and_activations_from_log(log, RATE_HZ, lag_ticks=LAG_TICKS)
    config = MapConfig()
    exact = dataclasses.replace(config, curvature_samples=None)
    trainlm = dataclasses.replace(config, **TRAINLM_SETTINGS)

    fits, exact_fits, trainlm_fits, peers = [], [], [], []
    for seed in SEEDS:
        fits.append(fit_ours(kin, act, seed, config))
        exact_fits.append(fit_ours(kin, act, seed, exact))
        trainlm_fits.append(fit_ours(kin, act, seed, trainlm))
        peers.append(fit_peer(kin, act, seed))
    peer_s = [wall for wall, _, _ in peers]
    peer_mse = statistics.median(mse for _, _, mse in peers)

    to_peer = []
    for seed, (_, record, _), (_, _, mse) in zip(SEEDS, fits, peers, strict=True):
        epoch = next((e for e, v in enumerate(record.val_mse_per_epoch) if v < mse), record.epochs)
        to_peer.append(fit_ours(kin, act, seed, dataclasses.replace(config, max_epochs=epoch)))

    refine_kin, refine_act = refinement_data(fits[0][0], kin, act, rig)
    rig.close()
    refinements = [time_refinement(fits[0][0], refine_kin, refine_act) for _ in SEEDS]
    probe = thread_probe(kin, act)
    note = machine_note(load_start)

    def lm_row(case: str, results: list[tuple[InverseMap, TrainingRecord, float]], floor: float | None,
               **extra: object) -> dict:
        times = [wall for _, _, wall in results]
        records = [record for _, record, _ in results]
        mse = statistics.median(record.test_mse for record in records)
        ratio = statistics.median(times) / statistics.median(peer_s)
        lower_every_seed = all(record.test_mse < peer_mse_s for record, (_, _, peer_mse_s)
                               in zip(records, peers, strict=True))
        check: dict[str, object] = {}
        if floor is not None:
            check = {
                "floor_met": lower_every_seed and ratio <= floor,
                "floor": (f"≤ {floor}× scikit-learn's MLPRegressor's time at a lower test MSE on every "
                          f"seed (time ratio {ratio:.2f}, median MSE {mse:.4f} vs {peer_mse:.4f})"),
            }
        return row(
            BENCH,
            case,
            times,
            epochs=statistics.median(record.epochs for record in records),
            test_mse=mse,
            ratio=ratio,
            **check,
            per_seed_epochs=[record.epochs for record in records],
            per_seed_trial_steps=[record.trial_steps for record in records],
            per_seed_test_mse=[record.test_mse for record in records],
            per_seed_s=times,
            ms_per_epoch=statistics.median(
                1e3 * wall / max(record.epochs, 1) for record, wall in zip(records, times, strict=True)
            ),
            torch_threads=records[0].torch_threads,
            curvature_samples=records[0].curvature_samples,
            **extra,
        )

    return [
        lm_row(
            "lm_fit_30k",
            fits,
            FIT_FLOOR,
            data=f"SimRig {SCENE} scene, {N_BABBLE} ticks of babbling, {'cached' if cached else 'simulated'}",
            lag_ticks=LAG_TICKS,
            machine=note,
        ),
        lm_row("lm_fit_30k_exact", exact_fits, EXACT_FLOOR),
        lm_row("lm_fit_30k_trainlm", trainlm_fits, None),
        row(
            BENCH,
            "sklearn_mlp_default",
            peer_s,
            epochs=statistics.median(n_iter for _, n_iter, _ in peers),
            test_mse=peer_mse,
            per_seed_epochs=[n_iter for _, n_iter, _ in peers],
            per_seed_test_mse=[mse for _, _, mse in peers],
            per_seed_s=peer_s,
            blas_threads=note["sklearn_blas_threads"],
        ),
        lm_row("lm_fit_to_peer_level", to_peer, None),
        row(
            BENCH,
            "lm_refine_31.6k",
            [wall for wall, _ in refinements],
            epochs=refinements[0][1].epochs,
            test_mse=refinements[0][1].test_mse,
            n_samples=refinements[0][1].n_samples,
            drop_fraction=0.0,
            torch_threads=refinements[0][1].torch_threads,
            curvature_samples=refinements[0][1].curvature_samples,
        ),
        row(
            BENCH,
            "lm_epochs_2_threads",
            probe.pop("times_s"),
            epochs=THREAD_PROBE_EPOCHS,
            torch_threads=2,
            **probe,
        ),
    ]


if __name__ == "__main__":
    for result in run():
        print(result)
