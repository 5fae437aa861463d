"""Levenberg-Marquardt: Jacobian vs finite differences, the step vs its closed form, trainlm semantics."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from margnet.core.errors import ConfigError
from margnet.nn import LMConfig, Network, architecture, initialize
from margnet.nn import _torchnet as tn
from margnet.nn.lm import LMTrainer, train_lm


def small_problem(rng, arch="cfnn2", h=4, n_in=3, n=300):
    net = Network(architecture(arch, h), n_in, 3)
    initialize(net, np.tile([-1.0, 1.0], (n_in, 1)), 3)
    U = rng.uniform(-1, 1, size=(n, n_in))
    T = np.stack([np.sin(2 * U[:, 0]) * U[:, 1], U[:, 2] ** 2 - 0.3, np.tanh(U.sum(axis=1))], axis=1)
    return net, U, T


def numeric_jacobian(net, U, w, eps=1e-6):
    x0 = net.get_flat()
    cols = []
    for i in range(x0.size):
        xp, xm = x0.copy(), x0.copy()
        xp[i] += eps
        xm[i] -= eps
        a, b = net.copy(), net.copy()
        a.set_flat(xp)
        b.set_flat(xm)
        cols.append(((a.forward(U) - b.forward(U)) * w / (2 * eps)).reshape(-1))
    return np.stack(cols, axis=1)


@pytest.mark.parametrize("arch", ["cfnn1", "cfnn2", "ftdnn"])
def test_analytic_jacobian_matches_finite_differences(rng, arch):
    net, U, _ = small_problem(rng, arch, h=3, n_in=4, n=20)
    w = np.array([0.5, 2.0, 1.5])
    x = torch.as_tensor(net.get_flat())
    y, J = tn.jacobian(net.arch, tn.unflatten(x, net.shapes), net.shapes, torch.as_tensor(U), torch.as_tensor(w))
    np.testing.assert_allclose(y.numpy(), net.forward(U), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(J.numpy(), numeric_jacobian(net, U, w), rtol=1e-6, atol=1e-8)


def test_jejj_and_one_step_equal_the_closed_form(rng):
    net, U, T = small_problem(rng, n=257)  # not a multiple of the chunk: exercises the tail
    gain = np.array([2.0, 0.5, 1.0])
    lm = LMTrainer(net, gain, (U, T), None, LMConfig(chunk=50, device="cpu"))
    x = torch.as_tensor(net.get_flat())
    perf, je, jj, grad = lm.jejj(x)
    w = 1.0 / gain
    J = numeric_jacobian(net, U, w)
    e = ((T - net.forward(U)) * w).reshape(-1)
    ne = e.size
    np.testing.assert_allclose(perf, e @ e / ne, rtol=1e-12)
    np.testing.assert_allclose(jj.numpy(), J.T @ J / ne, rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(je.numpy(), J.T @ e / ne, rtol=1e-5, atol=1e-9)
    np.testing.assert_allclose(grad, 2 * np.linalg.norm(J.T @ e / ne), rtol=1e-5)
    mu = 0.01
    dx, ok = lm.step(jj, je, mu)
    assert ok
    # trainlm: dX = -(jj + I mu) \ je with its sign convention; ours is the same step
    want = np.linalg.solve(J.T @ J / ne + mu * np.eye(J.shape[1]), J.T @ e / ne)
    np.testing.assert_allclose(dx.numpy(), want, rtol=1e-4, atol=1e-8)
    # plain mu * I, not Marquardt's mu * diag(jj): the two differ here
    marq = np.linalg.solve(J.T @ J / ne + mu * np.diag(np.diag(J.T @ J / ne)), J.T @ e / ne)
    assert np.abs(dx.numpy() - marq).max() > 1e-3
    # a small step decreases the MSE (Gauss-Newton direction)
    assert lm.perf(x + dx, lm.train) < perf


def test_step_reports_a_singular_system():
    lm_cfg = LMConfig(device="cpu")
    net = Network(architecture("cfnn1", 1), 1, 3)
    lm = LMTrainer(net, np.ones(3), (np.zeros((4, 1)), np.zeros((4, 3))), None, lm_cfg)
    jj = -torch.eye(net.n_params, dtype=torch.float64)
    _, ok = lm.step(jj, torch.ones(net.n_params, dtype=torch.float64), 1e-3)
    assert not ok


def test_lm_fits_a_smooth_map_and_mu_follows_trainlm(rng):
    net, U, T = small_problem(rng, n=400)
    res = train_lm(net, np.ones(3), (U, T), None, LMConfig(epochs=60, device="cpu"))
    h = res.history
    assert h[0]["perf"] > 10 * h[-1]["perf"]
    assert res.stopped == "maximum epoch reached" and res.epochs == 60 and len(h) == 61
    # mu starts at 0.001, and every epoch multiplies it by mu_dec * mu_inc^k (k >= 0 retries)
    assert h[0]["mu"] == 0.001
    for a, b in zip(h[:-1], h[1:], strict=True):
        k = np.log10(b["mu"] / a["mu"]) + 1
        assert k >= -1e-9 and abs(k - round(k)) < 1e-9 or b["mu"] == 1e-20
    # training performance never increases (a step is only taken when it lowers the MSE)
    perfs = [r["perf"] for r in h]
    assert all(p2 <= p1 for p1, p2 in zip(perfs, perfs[1:], strict=False))


def test_validation_stop_keeps_the_best_validation_weights(rng):
    net, U, T = small_problem(rng, n=200)
    Uv = rng.uniform(-1, 1, size=(100, 3))
    Tv = rng.normal(size=(100, 3))  # unrelated targets: validation error soon rises
    res = train_lm(net, np.ones(3), (U, T), (Uv, Tv), LMConfig(epochs=200, device="cpu"))
    assert res.stopped == "validation stop"
    v = [r["vperf"] for r in res.history]
    assert res.best_epoch == int(np.argmin(v))
    assert res.history[-1]["val_fail"] == 6
    best = net.copy()
    best.set_flat(res.flat)
    np.testing.assert_allclose(np.mean((best.forward(Uv) - Tv) ** 2), min(v), rtol=1e-10)


def test_other_stop_criteria(rng):
    net, U, T = small_problem(rng, n=100)
    assert train_lm(net, np.ones(3), (U, T), None, LMConfig(goal=1e9, device="cpu")).stopped == "performance goal met"
    assert train_lm(net, np.ones(3), (U, T), None, LMConfig(min_grad=1e9, device="cpu")).stopped == \
        "minimum gradient reached"
    r = train_lm(net, np.ones(3), (U, T), None, LMConfig(max_time_s=1e-9, device="cpu"))
    assert r.stopped == "maximum time elapsed" and r.epochs == 0
    r = train_lm(net, np.ones(3), (U, T), None, LMConfig(mu=1e10, mu_max=1e10, device="cpu"))
    assert r.stopped == "maximum mu reached" and r.epochs == 0


def test_lm_config_validation():
    with pytest.raises(ConfigError):
        LMConfig(mu_dec=2.0)
    with pytest.raises(ConfigError):
        LMConfig(max_time_s=0)


@pytest.mark.parametrize("jtj", ["dense", "factored"])
def test_large_net_path_dsyrk_equals_plain_product(rng, jtj):
    # >= 1024 parameters takes the dsyrk branch of the dense path on CPU; compare both paths
    # with J^T J from the same Jacobian
    net = Network(architecture("cfnn2", 20), 16, 3)
    assert net.n_params >= 1024
    initialize(net, np.tile([-1.0, 1.0], (16, 1)), 1)
    U, T = rng.uniform(-1, 1, (90, 16)), rng.normal(size=(90, 3))
    lm = LMTrainer(net, np.ones(3), (U, T), None, LMConfig(chunk=32, device="cpu", jtj=jtj))
    assert (lm.factored is not None) == (jtj == "factored")
    x = torch.as_tensor(net.get_flat())
    _, je, jj, _ = lm.jejj(x)
    y, J = tn.jacobian(net.arch, tn.unflatten(x, net.shapes), net.shapes, torch.as_tensor(U),
                       torch.ones(3, dtype=torch.float64))
    e = (torch.as_tensor(T) - y).reshape(-1)
    np.testing.assert_allclose(jj.numpy(), (J.T @ J).numpy() / e.numel(), rtol=1e-10, atol=1e-13)
    np.testing.assert_allclose(je.numpy(), (J.T @ e).numpy() / e.numel(), rtol=1e-10, atol=1e-13)


def test_lm_is_deterministic(rng):
    net, U, T = small_problem(rng, n=150)
    a = train_lm(net, np.ones(3), (U, T), None, LMConfig(epochs=8, device="cpu"))
    b = train_lm(net, np.ones(3), (U, T), None, LMConfig(epochs=8, device="cpu"))
    np.testing.assert_array_equal(a.flat, b.flat)
    assert [r["mu"] for r in a.history] == [r["mu"] for r in b.history]


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the error raised without a GPU")
def test_cuda_request_without_gpu_is_a_config_error(rng):
    net, U, T = small_problem(rng, n=10)
    with pytest.raises(ConfigError, match="no CUDA device"):
        LMTrainer(net, np.ones(3), (U, T), None, LMConfig(device="cuda"))
