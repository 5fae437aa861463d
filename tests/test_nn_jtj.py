"""Factored J^T J (margnet.nn.jtj) against the dense Jacobian, and LM runs on both paths."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from margnet.core.errors import ConfigError
from margnet.nn import LMConfig, Network, architecture, initialize
from margnet.nn import _torchnet as tn
from margnet.nn.jtj import FactoredJTJ
from margnet.nn.lm import LMTrainer, train_lm


def _net(arch, h, n_in, seed=0):
    net = Network(architecture(arch, h), n_in, 3)
    initialize(net, np.tile([-1.0, 1.0], (n_in, 1)), seed)
    return net


def _dense(net, U, T, w):
    x = torch.as_tensor(net.get_flat())
    y, J = tn.jacobian(net.arch, tn.unflatten(x, net.shapes), net.shapes, torch.as_tensor(U), torch.as_tensor(w))
    J = J.numpy()
    e = ((T - y.numpy()) * w).reshape(-1)
    return e @ e, J.T @ e, J.T @ J


def _factored(net, U, T, w, dtype, chunk):
    f = FactoredJTJ(net.arch, net.shapes, w, dtype)
    acc = f.start(net.params)
    for s in range(0, len(U), chunk):
        f.chunk(net.params, U[s:s + chunk], T[s:s + chunk], acc)
    return f.finish(acc)


@pytest.mark.parametrize(("arch", "h", "n_in"), [("cfnn1", 5, 3), ("cfnn2", 4, 5), ("cfnn2", 1, 2), ("ftdnn", 3, 8)])
def test_factored_equals_the_dense_jacobian_products(rng, arch, h, n_in):
    net = _net(arch, h, n_in)
    U, T = rng.uniform(-1, 1, (203, n_in)), rng.normal(size=(203, 3))
    w = np.array([0.5, 2.0, 1.3])  # unequal output weights: the w_u factors must land right
    sse, je, jj = _dense(net, U, T, w)
    fs, fe, fj = _factored(net, U, T, w, np.float64, chunk=64)  # 203 = 3 chunks + a tail
    np.testing.assert_allclose(fs, sse, rtol=1e-12)
    np.testing.assert_allclose(fe, je, rtol=1e-11, atol=1e-12 * np.abs(je).max())
    np.testing.assert_allclose(fj, jj, rtol=1e-11, atol=1e-12 * np.abs(jj).max())
    assert np.array_equal(fj, fj.T)
    _, fe32, fj32 = _factored(net, U, T, w, np.float32, chunk=64)
    assert np.abs(fj32 - jj).max() <= 1e-6 * np.abs(jj).max()
    np.testing.assert_allclose(fe32, je, rtol=1e-11, atol=1e-12 * np.abs(je).max())  # J^T e stays float64


def test_multiply_adds_of_cfnn2h34_by_block():
    # CFNN2H34 on 16 inputs: layer 1 sources [u, 1] (17), layer 2 [u, a1, 1] (51),
    # output [u, a1, a2, 1] (85); symmetric blocks keep i <= i' and j <= j'
    f = FactoredJTJ(architecture("cfnn2", 34), _net("cfnn2", 34, 16).shapes, np.ones(3))
    want = (595 * 153          # (1, 1): 34*35/2 neuron pairs x 17*18/2 source pairs
            + 34 * 34 * 17 * 51  # (1, 2)
            + 3 * 34 * 17 * 85   # (1, out): per output u
            + 595 * 1326         # (2, 2): sigma' pairs x 51*52/2
            + 34 * 51 * 85       # (2, out): sigma' x s_2 against s_out
            + 85 * 85)           # (out, out)
    assert f.multiply_adds_per_sample() == want == 2_184_262
    assert 3 * 2567 ** 2 // 2 / want > 4.5  # the dense symmetric update


def test_lm_paths_take_the_same_steps(rng):
    net = _net("cfnn2", 6, 4, seed=2)
    U = rng.uniform(-1, 1, (400, 4))
    T = np.stack([np.sin(2 * U[:, 0]) * U[:, 1], U[:, 2] ** 2 - 0.3, np.tanh(U.sum(axis=1))], axis=1)
    runs = {}
    for name, kw in {"dense": {"jtj": "dense"}, "f64": {"jtj": "factored"},
                     "f32": {"jtj": "factored", "jtj_dtype": "float32"}}.items():
        runs[name] = train_lm(net, np.array([1.0, 0.5, 2.0]), (U, T), None,
                              LMConfig(epochs=25, device="cpu", chunk=128, **kw))
    ref = runs["dense"]
    for name in ("f64", "f32"):
        r = runs[name]
        assert r.epochs == ref.epochs and r.stopped == ref.stopped
        assert [h["mu"] for h in r.history] == [h["mu"] for h in ref.history], name  # same accepted steps
        tol = 1e-10 if name == "f64" else 1e-3  # float32 products: measured 6e-4 at most here
        np.testing.assert_allclose([h["perf"] for h in r.history], [h["perf"] for h in ref.history], rtol=tol)
    np.testing.assert_allclose(runs["f64"].flat, ref.flat, rtol=1e-8, atol=1e-10)


def test_jtj_settings_are_checked(rng):
    with pytest.raises(ConfigError, match="jtj must be"):
        LMConfig(jtj="sparse")
    with pytest.raises(ConfigError, match="jtj_dtype"):
        LMConfig(jtj_dtype="float16")
    net = _net("cfnn1", 2, 2)
    lm = LMTrainer(net, np.ones(3), (rng.normal(size=(8, 2)), rng.normal(size=(8, 3))), None, LMConfig(device="cpu"))
    assert lm.factored is not None  # auto = factored on the CPU


@pytest.mark.parametrize(("arch", "h", "n_in"), [("cfnn1", 5, 3), ("cfnn2", 4, 5), ("ftdnn", 3, 8)])
def test_stacked_gradient_equals_autograd(rng, arch, h, n_in):
    net = _net(arch, h, n_in)
    U, T = torch.as_tensor(rng.uniform(-1, 1, (40, n_in))), torch.as_tensor(rng.normal(size=(40, 3)))
    w = torch.tensor([0.5, 2.0, 1.3], dtype=torch.float64)
    x = torch.as_tensor(net.get_flat()).clone().requires_grad_(True)
    e = (T - tn.forward(net.arch, tn.unflatten(x, net.shapes), U)) * w
    (e * e).mean().backward()
    sn = tn.StackedNet(net.arch, net.shapes, n_in)
    theta = x.detach()[sn.perm].clone()
    g = torch.zeros_like(theta)
    buf = torch.empty((40, sn.width), dtype=torch.float64)
    sn.loss_grad(theta, g, U, T, w, buf, torch.empty_like(buf))
    np.testing.assert_allclose(g[sn.inv].numpy(), x.grad.numpy(), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize(("arch", "h", "n_in"), [("cfnn2", 4, 5), ("ftdnn", 3, 8)])
def test_compiled_adam_epoch_equals_torch_adam(rng, arch, h, n_in):
    # the CPU epoch kernel against torch.optim.Adam + autograd, same samples in the same order
    from margnet.nn.fast import _Adam

    net = _net(arch, h, n_in)
    U, T = rng.uniform(-1, 1, (100, n_in)), rng.normal(size=(100, 3))
    Ut, Tt = torch.as_tensor(U), torch.as_tensor(T)
    w = torch.tensor([0.5, 2.0, 1.3], dtype=torch.float64)
    perm = torch.randperm(100, generator=torch.Generator().manual_seed(1))
    x = torch.as_tensor(net.get_flat()).clone().requires_grad_(True)
    opt = torch.optim.Adam([x], lr=0.01)
    for lr in (0.01, 0.005):  # two epochs, the second with another learning rate
        for g in opt.param_groups:
            g["lr"] = lr
        for i in range(0, 100, 32):  # 100 = 3 batches + a tail of 4
            idx = perm[i:i + 32]
            e = (Tt[idx] - tn.forward(net.arch, tn.unflatten(x, net.shapes), Ut[idx])) * w
            opt.zero_grad()
            (e * e).mean().backward()
            opt.step()
    for compiled in (True, False):  # the numba epoch (CPU) and the torch-op steps (the CUDA path)
        adam = _Adam(net, torch.as_tensor(net.get_flat()), 32, 0.01, (Ut, Tt, w))
        adam.cpu = compiled
        adam.epoch(perm, 32, 0.01)
        adam.epoch(perm, 32, 0.005)
        assert adam.t == 8
        np.testing.assert_allclose(adam.flat().numpy(), x.detach().numpy(), rtol=1e-10, atol=1e-12)


def test_vectorised_logistic_is_float32_accurate():
    from margnet.nn.adam_cpu import _logsig_column

    z = np.concatenate([np.linspace(-30, 30, 20001), [-200.0, -88.0, 88.0, 200.0, 0.0]]).astype(np.float32)
    out = z.copy()
    _logsig_column(out, np.float32(0.0), np.empty(z.size, np.float32), np.empty(z.size, np.int32), True)
    ref = 1.0 / (1.0 + np.exp(-z.astype(np.float64)))
    assert np.all(np.isfinite(out)) and out.min() >= 0.0 and out.max() <= 1.0
    assert np.max(np.abs(out - ref) / np.maximum(ref, 1e-30)) < 2e-7
