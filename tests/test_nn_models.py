"""Network topology, parameter counts, forward pass, delays, scaling, init and FLOPs."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from margnet.core.errors import ConfigError, DataError
from margnet.nn import MinMax, Network, architecture, count_parameters, delay_embed, flops_per_sample, initialize
from margnet.nn.init import calcnw
from margnet.nn.models import tensor_shapes


def logsig(z):
    return 1.0 / (1.0 + np.exp(-z))


def test_cfnn2_h34_has_the_papers_2567_parameters():
    assert count_parameters(architecture("cfnn2", 34), 16, 3) == 2567


@pytest.mark.parametrize(
    ("arch", "h", "n_ch", "expected"),
    [
        # CFNN1: IW1 + b1 + IW2 + LW2_1 + b2
        ("cfnn1", 18, 16, 18 * 16 + 18 + 3 * 16 + 3 * 18 + 3),
        # FTDNN (timedelaynet): 64 delayed inputs, no input->output or skip connections
        ("ftdnn", 25, 16, 25 * 64 + 25 + 3 * 25 + 3),
        ("cfnn2", 10, 9, 10 * 9 + 10 + 10 * 9 + 10 * 10 + 10 + 3 * 9 + 3 * 20 + 3),
    ],
)
def test_parameter_counts(arch, h, n_ch, expected):
    a = architecture(arch, h)
    assert count_parameters(a, n_ch * len(a.delays), 3) == expected


def test_cascade_connections_match_cascadeforwardnet():
    shapes = tensor_shapes(architecture("cfnn2", 5), 4, 3)
    assert shapes == {"IW1": (5, 4), "b1": (5,), "IW2": (5, 4), "LW2_1": (5, 5), "b2": (5,),
                      "IW3": (3, 4), "LW3_1": (3, 5), "LW3_2": (3, 5), "b3": (3,)}
    assert tensor_shapes(architecture("ftdnn", 5), 64, 3) == {"IW1": (5, 64), "b1": (5,), "LW2_1": (3, 5),
                                                              "b2": (3,)}


def test_bad_architectures_are_config_errors():
    with pytest.raises(ConfigError, match="unknown architecture"):
        architecture("mlp", 10)
    with pytest.raises(ConfigError, match="positive integer"):
        architecture("cfnn1", 0)


def test_forward_equals_explicit_cascade_formula(rng):
    net = Network(architecture("cfnn2", 7), 5, 3)
    net.set_flat(rng.normal(size=net.n_params))
    U = rng.normal(size=(50, 5))
    p = net.params
    a1 = logsig(U @ p["IW1"].T + p["b1"])
    a2 = logsig(U @ p["IW2"].T + a1 @ p["LW2_1"].T + p["b2"])
    y = U @ p["IW3"].T + a1 @ p["LW3_1"].T + a2 @ p["LW3_2"].T + p["b3"]
    np.testing.assert_allclose(net.forward(U), y, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(net.forward(U, batch=7), y, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(net.forward(U, dtype=np.float32), y, rtol=1e-4, atol=1e-4)


def test_flat_roundtrip_and_order(rng):
    net = Network(architecture("cfnn1", 3), 2, 3)
    v = rng.normal(size=net.n_params)
    net.set_flat(v)
    np.testing.assert_array_equal(net.get_flat(), v)
    np.testing.assert_array_equal(net.params["IW1"].ravel(), v[:6])  # IW1 comes first, row-major
    with pytest.raises(ValueError):
        net.set_flat(v[:-1])


def test_delay_line_repeats_first_sample_and_respects_scenarios():
    U = np.arange(10, dtype=float)[:, None] * np.array([[1.0, 10.0]])
    seg = np.array([0, 0, 0, 0, 1, 1, 1, 1, 1, 1])
    D = delay_embed(U, seg, (0, 1, 2, 3))
    assert D.shape == (10, 8)
    # tap d of channel 0 sits at column 2 * d
    lag3 = D[:, 6]
    np.testing.assert_array_equal(lag3, [0, 0, 0, 0, 4, 4, 4, 4, 5, 6])
    np.testing.assert_array_equal(D[:, 2], [0, 0, 1, 2, 4, 4, 5, 6, 7, 8])
    np.testing.assert_array_equal(D[:, 1], U[:, 1])
    # no seg: one scenario
    np.testing.assert_array_equal(delay_embed(U, None, (0, 2))[:, 2], [0, 0, 0, 1, 2, 3, 4, 5, 6, 7])
    with pytest.raises(DataError, match="seg must have shape"):
        delay_embed(U, seg[:-1], (0, 1))


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(1, 6), min_size=1, max_size=6), st.integers(0, 3))
def test_delay_line_never_crosses_a_boundary(lengths, d):
    seg = np.repeat(np.arange(len(lengths)), lengths)
    U = np.arange(seg.size, dtype=float)[:, None]
    D = delay_embed(U, seg, (0, d))
    src = D[:, 1].astype(int)
    assert np.all(seg[src] == seg)  # the delayed sample comes from the same scenario
    assert np.all(src <= np.arange(seg.size))  # and never from the future
    assert np.all((src == np.arange(seg.size) - d) | (src == np.searchsorted(seg, seg)))


def test_mapminmax_and_removeconstantrows(rng):
    X = rng.normal(size=(100, 4)) * [1.0, 5.0, 0.1, 1.0] + [0, 3, -2, 0]
    X[:, 3] = 7.0  # constant row -> removed
    s = MinMax.fit(X)
    np.testing.assert_array_equal(s.keep, [0, 1, 2])
    U = s.apply(X)
    np.testing.assert_allclose(U.min(axis=0), -1.0)
    np.testing.assert_allclose(U.max(axis=0), 1.0)
    # MATLAB's formula as written
    j = 1
    want = (1 - -1) * (X[:, j] - X[:, j].min()) / (X[:, j].max() - X[:, j].min()) + -1
    np.testing.assert_allclose(U[:, 1], want, rtol=1e-12)
    # reverse on outputs
    Y = rng.normal(size=(50, 3)) * 3
    so = MinMax.fit(Y, remove_constant=False)
    np.testing.assert_allclose(so.reverse(so.apply(Y)), Y, rtol=1e-12, atol=1e-12)
    off = MinMax.fit(X, enabled=False)
    np.testing.assert_array_equal(off.apply(X), X)
    assert MinMax.from_dict(s.to_dict()).to_dict() == s.to_dict()
    with pytest.raises(DataError, match="every column is constant"):
        MinMax.fit(np.ones((5, 2)))


def test_nguyen_widrow_matches_calcnw_properties(rng):
    # all sources in [-1, 1]: |w_i| = 4 * 0.7 * S^(1/R) for every neuron; biases spread linearly
    s, r = 10, 4
    w, b = calcnw(np.tile([-1.0, 1.0], (r, 1)), s, (-4.0, 4.0), np.random.default_rng(0))
    np.testing.assert_allclose(np.linalg.norm(w, axis=1), 4 * 0.7 * s ** (1 / r))
    np.testing.assert_allclose(np.abs(b), 4 * 0.7 * s ** (1 / r) * np.abs(np.linspace(-1, 1, s)), atol=1e-12)
    # sources in [0, 1] (logsig outputs): weights doubled, bias shifted by -sum(w') / 2 * ...
    w2, b2 = calcnw(np.tile([0.0, 1.0], (r, 1)), s, (-4.0, 4.0), np.random.default_rng(0))
    np.testing.assert_allclose(w2, 2 * w)
    np.testing.assert_allclose(b2, b - w.sum(axis=1))
    # the linear output layer falls back to rands (uniform [-1, 1]) as initnw does for purelin
    net = Network(architecture("cfnn2", 34), 16, 3)
    initialize(net, np.tile([-1.0, 1.0], (16, 1)), 5)
    assert np.all(np.abs(net.params["IW3"]) <= 1) and np.all(np.abs(net.params["b3"]) <= 1)
    a = net.copy()
    initialize(a, np.tile([-1.0, 1.0], (16, 1)), 5)
    np.testing.assert_array_equal(a.get_flat(), net.get_flat())  # seeded
    initialize(a, np.tile([-1.0, 1.0], (16, 1)), 6)
    assert not np.array_equal(a.get_flat(), net.get_flat())
    with pytest.raises(ConfigError, match="unknown init"):
        initialize(a, np.tile([-1.0, 1.0], (16, 1)), 6, "he")


def test_constant_source_gets_zero_weights():
    w, _ = calcnw(np.array([[-1.0, 1.0], [3.0, 3.0], [-1.0, 1.0]]), 5, (-4.0, 4.0), np.random.default_rng(1))
    np.testing.assert_array_equal(w[:, 1], 0.0)


def test_flops_reproduce_the_papers_5449_and_scale_with_shape():
    assert flops_per_sample(architecture("cfnn2", 34), 16) == 5449
    # the conventions, spelled out per item for the three architectures
    for arch, h in (("cfnn1", 18), ("cfnn2", 34), ("ftdnn", 25)):
        a = architecture(arch, h)
        n_in = 16 * len(a.delays)
        n_b = sum(a.hidden) + 3
        n_w = count_parameters(a, n_in) - n_b
        assert flops_per_sample(a, 16) == 2 * n_w + n_b + 4 * sum(a.hidden) + 6 * 16 + 6 * 3
        assert flops_per_sample(a, 16, convention="lean") == 2 * n_w + 3 * sum(a.hidden) + 2 * 16 + 2 * 3
    with pytest.raises(ConfigError):
        flops_per_sample(architecture("cfnn1", 3), 16, convention="nope")
