"""The inverse map: the closed-form Gauss–Newton algebra against autograd, the separable
Levenberg–Marquardt training (exact and sampled curvature), its damping rules, early
stopping, determinism, persistence, and configs recorded before the damping settings."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

import host_learner.inverse_map.gauss_newton as gauss_newton_module
from host_learner.errors import ConfigError, DataError
from host_learner.inverse_map import InverseMap, MapConfig, min_samples, split_indices
from host_learner.inverse_map.damping import MU_MIN, NielsenDamping, damping_for, predicted_reduction
from host_learner.inverse_map.gauss_newton import (
    CurvatureSample,
    curvature_sums,
    hidden_gradient,
    project,
    reduced_matrix,
)
from host_learner.inverse_map.network import NetShape, augment, forward
from host_learner.map_config import TRAINLM_SETTINGS
from host_learner.trajectory import JointRange
from host_learner.treadmill_config import TreadmillConfig

KIN_UNITS = np.array([30.0, 200.0, 3000.0, 40.0, 250.0, 4000.0])  # deg, deg/s, deg/s² scales


def teacher_data(n: int, seed: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """Samples of a known 6 → 4 → 2 network of the map's kind (tanh hidden units, linear
    outputs), inputs in kinematics-like units and outputs as activations around 0.5: after
    scaling to [−1, 1] the function is exactly one a 4-unit student can represent."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1, 1, (n, 6))
    w1, b1 = rng.normal(0, 0.8, (4, 6)), rng.normal(0, 0.3, 4)
    w2, b2 = rng.normal(0, 0.8, (2, 4)), rng.normal(0, 0.2, 2)
    outputs = np.tanh(x @ w1.T + b1) @ w2.T + b2
    return x * KIN_UNITS, 0.5 + 0.1 * outputs


def noisy_data(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A smooth function of the kinematics plus noise (for fits that must overfit)."""
    rng = np.random.default_rng(seed)
    kin = rng.uniform(-1, 1, (n, 6)) * KIN_UNITS
    clean = np.stack([np.sin(kin[:, 0] / 20), np.cos(kin[:, 3] / 30), kin[:, 1] / 400], axis=1)
    return kin, 0.5 + 0.3 * clean + rng.normal(0, 0.1, (n, 3))


def scaled_split(inverse_map: InverseMap, kin: np.ndarray, act: np.ndarray, idx: np.ndarray):
    """Inputs with the row of ones and targets of `idx`, in the map's scaled units."""
    s = inverse_map.scalers
    x = 2 * (torch.from_numpy(kin[idx]) - s["x_min"]) / (s["x_max"] - s["x_min"]) - 1
    t = 2 * (torch.from_numpy(act[idx]) - s["y_min"]) / (s["y_max"] - s["y_min"]) - 1
    return augment(x.T), t.T


def mse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.mean((a - b) ** 2))


def random_problem(n: int, shape: NetShape, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Random hidden weights W1, scaled inputs with the row of ones and targets, n samples."""
    generator = torch.Generator().manual_seed(seed)
    w1 = torch.randn(shape.hidden, shape.n_in + 1, dtype=torch.float64, generator=generator)
    inputs = augment(torch.rand(shape.n_in, n, dtype=torch.float64, generator=generator) * 2 - 1)
    target = torch.rand(shape.n_out, n, dtype=torch.float64, generator=generator) * 2 - 1
    return w1, inputs, target


def autograd_terms(w1: torch.Tensor, w2: torch.Tensor, inputs: torch.Tensor, target: torch.Tensor,
                   shape: NetShape) -> tuple[torch.Tensor, torch.Tensor]:
    """JᵀJ (P × P) and Jᵀe (P) of both layers from autograd's Jacobian of the outputs."""
    theta = torch.cat([w1.flatten(), w2.flatten()])
    jacobian = torch.autograd.functional.jacobian(lambda p: forward(p, inputs, shape).T.flatten(), theta)
    residual = (target - forward(theta, inputs, shape)).T.flatten()
    return jacobian.T @ jacobian, jacobian.T @ residual


@pytest.mark.parametrize("chunk", [16, 1024])
def test_gauss_newton_blocks_and_reduced_system_match_autograd(
    monkeypatch: pytest.MonkeyPatch, chunk: int
) -> None:
    monkeypatch.setattr(gauss_newton_module, "CHUNK_SAMPLES", chunk)
    shape = NetShape(6, 5, 3)
    w1, inputs, target = random_problem(70, shape)
    at = project(w1, inputs, target)
    jtj, jte = autograd_terms(at.w1, at.w2, inputs, target, shape)
    n1, n2 = shape.n_hidden_params, shape.hidden + 1
    sums = curvature_sums(inputs, at.hidden)
    w = at.w2[:, :-1]
    # the three blocks of JᵀJ as the module docstring writes them
    j1j1 = sums.r * torch.kron(w.T @ w, torch.ones(shape.n_in + 1, shape.n_in + 1, dtype=torch.float64))
    torch.testing.assert_close(jtj[:n1, :n1], j1j1, rtol=1e-12, atol=1e-12)
    for k in range(shape.n_out):
        block = jtj[:n1, n1 + k * n2 : n1 + (k + 1) * n2]
        torch.testing.assert_close(block, w[k].repeat_interleave(shape.n_in + 1)[:, None] * sums.q,
                                   rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(jtj[n1:, n1:], torch.block_diag(*[sums.gram] * shape.n_out),
                               rtol=1e-12, atol=1e-12)
    # the output layer is at the optimum of ‖e‖² + λ‖W2‖²: J2ᵀe = λ W2; J1ᵀe is the gradient
    ridge = gauss_newton_module.OUTPUT_RIDGE * float(sums.gram.diagonal().mean())
    torch.testing.assert_close(jte[n1:], ridge * at.w2.flatten(), rtol=1e-6, atol=1e-12)
    torch.testing.assert_close(hidden_gradient(at.w2, inputs, at.hidden, at.residual).flatten(), jte[:n1],
                               rtol=1e-12, atol=1e-12)
    # S is the Schur complement of JᵀJ (its output block ridged) on the hidden layer
    output_block = jtj[n1:, n1:] + ridge * torch.eye(n2 * shape.n_out, dtype=torch.float64)
    schur = jtj[:n1, :n1] - jtj[:n1, n1:] @ torch.linalg.solve(output_block, jtj[n1:, :n1])
    torch.testing.assert_close(reduced_matrix(at.w2, sums), schur, rtol=1e-10, atol=1e-10)


def test_reduced_step_is_the_full_step_damped_on_the_hidden_layer() -> None:
    shape = NetShape(6, 4, 2)
    w1, inputs, target = random_problem(50, shape, seed=3)
    at = project(w1, inputs, target)
    jtj, jte = autograd_terms(at.w1, at.w2, inputs, target, shape)
    sums = curvature_sums(inputs, at.hidden)
    ridge = gauss_newton_module.OUTPUT_RIDGE * float(sums.gram.diagonal().mean())
    mu, n1 = 0.3, shape.n_hidden_params
    # Gauss–Newton of ‖e‖² + λ‖W2‖² over both layers, damped by mu on the hidden layer only
    damped = jtj.clone()
    damped.diagonal()[:n1] += mu
    damped.diagonal()[n1:] += ridge
    full_step = torch.linalg.solve(damped, torch.cat([jte[:n1], jte[n1:] - ridge * at.w2.flatten()]))
    reduced = reduced_matrix(at.w2, sums)
    reduced.diagonal().add_(mu)
    step = torch.linalg.solve(reduced, hidden_gradient(at.w2, inputs, at.hidden, at.residual).flatten())
    torch.testing.assert_close(step, full_step[:n1], rtol=1e-9, atol=1e-10)


def test_predicted_reduction_is_the_linear_models_for_the_full_damped_step() -> None:
    shape = NetShape(6, 4, 2)
    w1, inputs, target = random_problem(50, shape, seed=4)
    at = project(w1, inputs, target)
    theta = torch.cat([at.w1.flatten(), at.w2.flatten()])
    jacobian = torch.autograd.functional.jacobian(lambda p: forward(p, inputs, shape).T.flatten(), theta)
    residual = (target - forward(theta, inputs, shape)).T.flatten()
    jtj, jte = jacobian.T @ jacobian, jacobian.T @ residual
    ridge = gauss_newton_module.OUTPUT_RIDGE * float((at.hidden @ at.hidden.T).diagonal().mean())
    mu, n1 = 0.7, shape.n_hidden_params
    damped = jtj.clone()
    damped.diagonal()[:n1] += mu
    damped.diagonal()[n1:] += ridge
    full_step = torch.linalg.solve(damped, torch.cat([jte[:n1], jte[n1:] - ridge * at.w2.flatten()]))
    # ‖e‖² + λ‖W2‖² minus its linear model after the step over both layers
    after = residual - jacobian @ full_step
    w2_after = at.w2.flatten() + full_step[n1:]
    model_drop = at.loss - float(after @ after + ridge * (w2_after @ w2_after))
    gradient = hidden_gradient(at.w2, inputs, at.hidden, at.residual).flatten()
    reduced = reduced_matrix(at.w2, curvature_sums(inputs, at.hidden))
    reduced.diagonal().add_(mu)
    step = torch.linalg.solve(reduced, gradient)
    assert predicted_reduction(step, gradient, mu) == pytest.approx(model_drop, rel=1e-8)


def test_nielsen_damping_follows_the_gain_ratio_and_doubles_its_rise_on_each_rejection() -> None:
    damping = damping_for(MapConfig(damping="nielsen", mu=1.0))
    assert isinstance(damping, NielsenDamping)
    damping.accepted(1.0)  # the model predicted the drop exactly: the largest fall, ÷3
    assert damping.mu == pytest.approx(1 / 3)
    damping.accepted(0.5)  # 1 − 0³: unchanged
    assert damping.mu == pytest.approx(1 / 3)
    for _ in range(3):
        damping.rejected()  # ×2, ×4, ×8
    assert damping.mu == pytest.approx(64 / 3)
    damping.accepted(0.25)  # 1 − (−½)³ = 9/8, and the next rejection is ×2 again
    damping.rejected()
    assert damping.mu == pytest.approx(64 / 3 * 9 / 8 * 2)
    tiny = damping_for(MapConfig(damping="nielsen", mu=MU_MIN * 1.5))
    tiny.accepted(1.0)
    assert tiny.mu == MU_MIN


def test_trainlm_damping_multiplies_by_its_fixed_factors() -> None:
    damping = damping_for(MapConfig(damping="trainlm", mu=1.0, mu_up=10.0, mu_down=0.1))
    damping.rejected()
    damping.rejected()
    assert damping.mu == 100.0
    damping.accepted(1.0)  # the gain ratio is not used
    assert damping.mu == pytest.approx(10.0)


def test_projection_solves_the_output_layer_by_least_squares() -> None:
    shape = NetShape(6, 5, 3)
    w1, inputs, target = random_problem(80, shape, seed=1)
    at = project(w1, inputs, target)
    gram = at.hidden @ at.hidden.T
    ridge = gauss_newton_module.OUTPUT_RIDGE * float(gram.diagonal().mean())
    eye = torch.eye(len(gram), dtype=torch.float64)
    ridged = torch.linalg.solve(gram + ridge * eye, at.hidden @ target.T).T
    torch.testing.assert_close(at.w2, ridged, rtol=1e-10, atol=1e-12)
    # the ridge is far below the fit: close to the plain least-squares solution
    plain = torch.linalg.lstsq(at.hidden.T, target.T).solution.T
    torch.testing.assert_close(at.w2, plain, rtol=1e-6, atol=1e-8)
    torch.testing.assert_close(at.residual, target - at.w2 @ at.hidden, rtol=0, atol=1e-14)
    assert at.loss == pytest.approx(float((at.residual**2).sum() + ridge * (at.w2**2).sum()), rel=1e-14)
    # a hidden unit copied exactly makes G singular; the ridge keeps the solution finite
    twin = project(torch.cat([w1, w1[:1]]), inputs, target)
    assert torch.isfinite(twin.w2).all() and twin.loss == pytest.approx(at.loss, rel=1e-6)


def test_sampled_curvature_takes_disjoint_blocks_of_seeded_permutations() -> None:
    sampler = CurvatureSample(60, 20, np.random.default_rng(1))
    first_pass = [sampler.columns() for _ in range(3)]
    assert torch.equal(torch.sort(torch.cat(first_pass)).values, torch.arange(60))
    second_pass = sampler.columns()  # a new permutation
    assert not any(torch.equal(second_pass, block) for block in first_pass)
    again = CurvatureSample(60, 20, np.random.default_rng(1))
    assert all(torch.equal(again.columns(), block) for block in first_pass)
    assert CurvatureSample(60, None, np.random.default_rng(1)).columns() is None
    assert CurvatureSample(60, 100, np.random.default_rng(1)).size == 60


def test_sampled_curvature_is_the_reduced_matrix_of_its_block_scaled_to_the_split() -> None:
    shape = NetShape(6, 4, 3)
    w1, inputs, target = random_problem(60, shape)
    at = project(w1, inputs, target)
    sampled = CurvatureSample(60, 20, np.random.default_rng(1)).matrix(at, inputs)
    block = CurvatureSample(60, 20, np.random.default_rng(1)).columns()
    sums = curvature_sums(inputs[:, block], at.hidden[:, block])
    torch.testing.assert_close(sampled, 3 * reduced_matrix(at.w2, sums), rtol=1e-12, atol=1e-12)
    exact = CurvatureSample(60, None, np.random.default_rng(1)).matrix(at, inputs)
    assert torch.equal(exact, reduced_matrix(at.w2, curvature_sums(inputs, at.hidden)))


def test_lm_with_sampled_curvature_still_recovers_a_known_network() -> None:
    kin, act = teacher_data(600)
    config = MapConfig(hidden=4, max_epochs=100, max_fail=100, curvature_samples=128)
    _, record = InverseMap.fit(kin, act, config=config, seed=0)
    assert record.curvature_samples == 128 < record.n_train
    assert record.test_mse < 1e-7 * act.var()
    # curvature from 128 of 420 samples, but each step accepted on the whole training split
    assert np.all(np.diff(record.train_mse_per_epoch) < 0)


def test_lm_recovers_a_known_network_and_beats_gradient_descent() -> None:
    kin, act = teacher_data(600)
    config = MapConfig(hidden=4, max_epochs=40, max_fail=40)
    fitted, record = InverseMap.fit(kin, act, config=config, seed=0)
    assert record.curvature_samples == record.n_train  # fewer samples than the default: exact
    assert record.test_mse < 1e-7 * act.var()

    # Plain full-batch gradient descent from the same initial weights, same epoch budget,
    # best of a range of step sizes.
    start, _ = InverseMap.fit(kin, act, config=dataclasses.replace(config, max_epochs=0), seed=0)
    train_idx, _, test_idx = split_indices(len(kin), config.split, seed=0)
    x_train, t_train = scaled_split(start, kin, act, train_idx)
    gd_test_mse = []
    for lr in (0.1, 0.3, 1.0, 3.0):
        theta = torch.cat([start.w1.flatten(), start.w2.flatten()]).requires_grad_(True)
        for _ in range(record.epochs):
            loss = ((forward(theta, x_train, start.shape) - t_train) ** 2).mean()
            (grad,) = torch.autograd.grad(loss, theta)
            theta = (theta - lr * grad).detach().requires_grad_(True)
        descended = InverseMap(theta.detach(), start.scalers, config)
        gd_test_mse.append(mse(descended.predict(kin[test_idx]), act[test_idx]))
    assert record.test_mse < min(gd_test_mse) / 1000
    np.testing.assert_allclose(record.test_mse, mse(fitted.predict(kin[test_idx]), act[test_idx]), rtol=1e-9,
                               atol=1e-12 * act.var())


def test_early_stopping_keeps_the_best_validation_weights() -> None:
    kin, act = noisy_data(120)
    config = MapConfig(hidden=20, max_fail=4, min_val_improvement=0.0)
    fitted, record = InverseMap.fit(kin, act, config=config, seed=3)
    assert record.stop_reason == "validation"
    assert record.epochs - record.best_epoch == config.max_fail
    assert len(record.val_mse_per_epoch) == record.epochs + 1
    assert record.val_mse == min(record.val_mse_per_epoch) < record.val_mse_per_epoch[-1]
    _, val_idx, _ = split_indices(len(kin), config.split, seed=3)
    np.testing.assert_allclose(mse(fitted.predict(kin[val_idx]), act[val_idx]), record.val_mse, rtol=1e-9)


@pytest.mark.parametrize(("damping", "n", "data_seed", "seed"),
                         [("nielsen", 300, 0, 2), ("trainlm", 400, 2, 0)])
def test_early_stopping_counts_only_relative_progress_but_keeps_the_best_weights(
    damping: str, n: int, data_seed: int, seed: int
) -> None:
    kin, act = noisy_data(n, seed=data_seed)
    config = MapConfig(hidden=8, max_fail=3, min_val_improvement=0.01, damping=damping)
    fitted, record = InverseMap.fit(kin, act, config=config, seed=seed)
    val = record.val_mse_per_epoch
    progress = 0  # the last epoch whose validation MSE fell by 1 % from the previous such
    for epoch in range(1, len(val)):
        if val[epoch] < 0.99 * val[progress]:
            progress = epoch
    assert record.stop_reason == "validation" and record.epochs == progress + config.max_fail
    assert record.best_epoch == int(np.argmin(val)) > progress  # a smaller gain still kept
    _, val_idx, _ = split_indices(len(kin), config.split, seed=seed)
    np.testing.assert_allclose(mse(fitted.predict(kin[val_idx]), act[val_idx]), record.val_mse, rtol=1e-9)
    assert record.trial_steps >= record.epochs


def test_refinement_warm_starts_from_the_hidden_layer_and_keeps_the_scalers() -> None:
    kin, act = noisy_data(400, seed=1)
    fitted, first = InverseMap.fit(kin[:300], act[:300], config=MapConfig(hidden=6, max_epochs=5), seed=0)
    scalers = {name: value.clone() for name, value in fitted.scalers.items()}
    hidden_before = fitted.w1.clone()
    train_idx, val_idx, _ = split_indices(400, fitted.config.split, seed=7)
    # epoch 0 of the refinement: the hidden layer so far, its output layer solved anew
    x_train, t_train = scaled_split(fitted, kin, act, train_idx)
    start = project(hidden_before, x_train, t_train)
    x_val, t_val = scaled_split(fitted, kin, act, val_idx)
    half_range = (fitted.scalers["y_max"] - fitted.scalers["y_min"])[:, None] / 2
    start_val_mse = float((((t_val - forward(torch.cat([start.w1.flatten(), start.w2.flatten()]), x_val,
                                                     fitted.shape)) * half_range) ** 2).mean())
    record = fitted.refine(kin, act, seed=7)
    assert record.warm_start and not first.warm_start and record.n_samples == 400
    np.testing.assert_allclose(record.val_mse_per_epoch[0], start_val_mse, rtol=1e-9)
    assert record.val_mse <= record.val_mse_per_epoch[0]
    np.testing.assert_allclose(mse(fitted.predict(kin[val_idx]), act[val_idx]), record.val_mse, rtol=1e-9)
    assert all(torch.equal(scalers[name], fitted.scalers[name]) for name in scalers)
    assert fitted.history == [first, record]


@pytest.mark.parametrize("curvature_samples", [None, 50])
def test_same_seed_gives_an_identical_map_and_another_seed_does_not(curvature_samples: int | None) -> None:
    kin, act = noisy_data(300)
    config = MapConfig(hidden=6, max_epochs=8, curvature_samples=curvature_samples)  # default threads
    first, record_a = InverseMap.fit(kin, act, config=config, seed=11)
    second, record_b = InverseMap.fit(kin, act, config=config, seed=11)
    other, _ = InverseMap.fit(kin, act, config=config, seed=12)
    assert torch.equal(first.w1, second.w1) and torch.equal(first.w2, second.w2)
    assert dataclasses.replace(record_a, wall_s=0.0) == dataclasses.replace(record_b, wall_s=0.0)
    assert not torch.equal(first.w1, other.w1)


def test_save_load_round_trip_gives_identical_predictions(tmp_path: Path) -> None:
    kin, act = noisy_data(300)
    fitted, _ = InverseMap.fit(kin, act, config=MapConfig(hidden=5, max_epochs=5), seed=0)
    fitted.refine(kin, act, seed=1)
    fitted.joint_range = JointRange((-10.0, 4.0), (30.0, 35.0))
    path = tmp_path / "map.pt"
    fitted.save(path)
    loaded = InverseMap.load(path)
    np.testing.assert_array_equal(loaded.predict(kin), fitted.predict(kin))
    assert loaded.config == fitted.config and loaded.shape == fitted.shape
    assert loaded.joint_range == fitted.joint_range
    assert loaded.history == fitted.history
    assert loaded.history[0].versions["torch"] == torch.__version__


def test_a_map_config_recorded_before_the_damping_settings_reads_as_trainlm(tmp_path: Path) -> None:
    recorded = json.loads(json.dumps(dataclasses.asdict(MapConfig(hidden=3, max_epochs=2))))
    for name in TRAINLM_SETTINGS:
        del recorded[name]  # as written before the settings existed
    old = dataclasses.replace(MapConfig(hidden=3, max_epochs=2), **TRAINLM_SETTINGS)
    assert old.damping == "trainlm" and old.min_val_improvement == 0.0
    assert MapConfig.from_dict(recorded) == old
    assert MapConfig.from_dict(json.loads(json.dumps(dataclasses.asdict(MapConfig())))) == MapConfig()
    # the readers of recorded configs: a session's settings and a map file
    session_config = json.loads(json.dumps(TreadmillConfig().to_dict()))
    session_config["map"] = recorded
    assert TreadmillConfig.from_dict(session_config).map == old
    fitted, _ = InverseMap.fit(*noisy_data(60), config=MapConfig(hidden=3, max_epochs=2))
    path = tmp_path / "old-config.pt"
    fitted.save(path)
    content = torch.load(path, weights_only=True)
    meta = json.loads(content["meta_json"])
    meta["config"] = recorded
    torch.save({"meta_json": json.dumps(meta), "tensors": content["tensors"]}, path)
    assert InverseMap.load(path).config == old


def test_load_rejects_a_file_that_is_not_a_map(tmp_path: Path) -> None:
    path = tmp_path / "junk.pt"
    path.write_bytes(b"not a torch file")
    with pytest.raises(DataError, match="not a readable inverse-map file"):
        InverseMap.load(path)


def test_load_refuses_a_map_of_the_tanh_output_format(tmp_path: Path) -> None:
    fitted, _ = InverseMap.fit(*noisy_data(60), config=MapConfig(hidden=3, max_epochs=1))
    path = tmp_path / "old.pt"
    fitted.save(path)
    content = torch.load(path, weights_only=True)
    meta = json.loads(content["meta_json"])
    meta["version"] = 1
    torch.save({"meta_json": json.dumps(meta), "tensors": content["tensors"]}, path)
    with pytest.raises(DataError, match=r"expected g2p-inverse-map version 2, got g2p-inverse-map "
                                        r"version 1 \(tanh output units: train the map again\)"):
        InverseMap.load(path)


def test_training_fixes_the_thread_count_and_restores_it() -> None:
    kin, act = noisy_data(100)
    before = torch.get_num_threads()
    _, record = InverseMap.fit(kin, act, config=MapConfig(hidden=3, max_epochs=2, torch_threads=1), seed=0)
    assert record.torch_threads == 1 and torch.get_num_threads() == before


def test_minimum_sample_count() -> None:
    assert min_samples((0.7, 0.15, 0.15)) == 17
    kin, act = noisy_data(16)
    with pytest.raises(DataError, match="need at least 17 samples to split 70/15/15, got 16"):
        InverseMap.fit(kin, act)
    InverseMap.fit(*noisy_data(17), config=MapConfig(max_epochs=1))


@pytest.mark.parametrize(
    ("corrupt", "message"),
    [
        (
            lambda k, a: (np.where(np.arange(6) == 2, np.nan, k), a),
            r"kinematics column 2 \(q̈1\) has nan at row 0",
        ),
        (lambda k, a: (k, a[:-1]), "different lengths: 50 vs 49"),
        (lambda k, a: (k[:, :5], a), "kinematics must have 6 columns"),
        (lambda k, a: (k.copy(), a.ravel()), "activations must be a 2-D array"),
        (
            lambda k, a: (np.column_stack([k[:, :4], np.full(len(k), 2.5), k[:, 5]]), a),
            r"kinematics column 4 \(q̇2\) is constant \(2.5\): scaling .* divide by zero",
        ),
        (lambda k, a: (k, np.column_stack([a[:, :2], np.zeros(len(a))])), "activations column 2 is constant"),
    ],
)
def test_bad_training_data_is_rejected(corrupt, message: str) -> None:
    kin, act = corrupt(*noisy_data(50))
    with pytest.raises(DataError, match=message):
        InverseMap.fit(kin, act)


def test_bad_configuration_is_rejected() -> None:
    with pytest.raises(ConfigError, match="hidden must be ≥ 1"):
        MapConfig(hidden=0)
    with pytest.raises(ConfigError, match="split must be three positive fractions"):
        MapConfig(split=(0.8, 0.15, 0.15))
    with pytest.raises(ConfigError, match="curvature_samples must be ≥ 1 or None"):
        MapConfig(curvature_samples=0)
    with pytest.raises(ConfigError, match="damping must be one of trainlm, nielsen, got 'marquardt'"):
        MapConfig(damping="marquardt")
    with pytest.raises(ConfigError, match=r"min_val_improvement must lie in \[0, 1\)"):
        MapConfig(min_val_improvement=1.0)


def test_predict_checks_its_input() -> None:
    fitted, _ = InverseMap.fit(*noisy_data(60), config=MapConfig(hidden=3, max_epochs=1))
    with pytest.raises(DataError, match=r"shape \(N, 6\)"):
        fitted.predict(np.zeros((4, 5)))
    with pytest.raises(DataError, match="NaN or inf"):
        fitted.predict(np.full((2, 6), np.inf))
