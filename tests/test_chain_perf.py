"""The estimator chain's fast paths give the numbers of the plain ones (issue 17, benchmarks/bench_chain.py).

Bit for bit where the arithmetic is the same (decimation in pieces, the first-usable-sample scan, the
CSV / TUM text); to float rounding where the order of operations changed (the baro Kalman kernel).
"""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest

from margnet.core.frames import quat_normalize
from margnet.features import imuf
from margnet.features.bias import _baro_kernel
from margnet.filters.common import first_init_index
from margnet.metrics.trajectory import TUM_HEADER, write_tum
from margnet.real.estimate import CSV_COLUMNS, _write_csv


@pytest.mark.parametrize("method", ["block", "butter"])
@pytest.mark.parametrize("shape", [(5003,), (5003, 1), (5003, 3), (5003, 4)])
@pytest.mark.parametrize("factor", [1, 2, 7, 10])
def test_decimate_in_pieces_is_one_pass(method, shape, factor):
    a = np.random.default_rng(0).normal(size=shape) * 10.0
    whole = imuf.decimate(a, factor, method, chunk=10**9)
    for chunk in (1, 9, 500, 4096):
        np.testing.assert_array_equal(imuf.decimate(a, factor, method, chunk=chunk), whole)
    assert whole.shape == (shape[0] // factor,) + shape[1:]
    if method == "block":
        m = shape[0] // factor
        np.testing.assert_array_equal(whole, a[: m * factor].reshape((m, factor) + shape[1:]).mean(axis=1))


def test_decimate_still_names_non_finite_values():
    a = np.ones((100, 3))
    a[57, 1] = np.nan
    with pytest.raises(Exception, match=r"1 non-finite values \(first at index \(57, 1\)\)"):
        imuf.decimate(a, 10, chunk=20)


def _first_init_reference(acc, mag):
    ok = np.all(np.isfinite(acc), axis=1) & np.any(acc != 0, axis=1)
    if mag is not None:
        ok &= np.all(np.isfinite(mag), axis=1) & np.any(mag != 0, axis=1)
    return int(np.argmax(ok)) if ok.any() else -1


def test_first_init_index_matches_the_masks():
    rng = np.random.default_rng(1)
    for _ in range(50):
        acc, mag = rng.normal(size=(20, 3)), rng.normal(size=(20, 3))
        for a in (acc, mag):
            k = rng.integers(0, 21)
            a[:k] = rng.choice([0.0, np.nan, np.inf], size=(k, 3))
        for m in (None, mag):
            assert first_init_index(acc, m) == _first_init_reference(acc, m)
    assert first_init_index(np.zeros((0, 3)), None) == -1


def _baro_reference(a_z, baro, dt, r, q_a, q_b):
    """The kernel as it was written first: matrix products, allocations per step."""
    n = a_z.shape[0]
    states = np.zeros((n, 3))
    x = np.array([baro[0], 0.0, 0.0])
    p = np.diag([r, 0.01, 0.05])
    F = np.array([[1.0, dt, -0.5 * dt * dt], [0.0, 1.0, -dt], [0.0, 0.0, 1.0]])
    Q = np.diag([0.25 * dt**4 * q_a, dt * dt * q_a, q_b * dt])
    for k in range(n):
        if k > 0:
            u = a_z[k - 1]
            x = np.array([x[0] + dt * x[1] - 0.5 * dt * dt * x[2] + 0.5 * dt * dt * u, x[1] - dt * x[2] + dt * u,
                          x[2]])
            p = F @ p @ F.T + Q
        gain = p[:, 0] / (p[0, 0] + r)
        x = x + gain * (baro[k] - x[0])
        p = p - np.outer(gain, p[0])
        states[k] = x
    return states


def test_baro_kernel_matches_the_matrix_form():
    rng = np.random.default_rng(2)
    a = rng.normal(size=3000)
    b = np.cumsum(rng.normal(size=3000)) * 0.01
    args = (a, b, 0.01, 0.06**2, 0.3**2, 1e-4)
    np.testing.assert_allclose(_baro_kernel(*args), _baro_reference(*args), rtol=1e-12, atol=1e-12)


def _rows(n, rng):
    t = np.round(np.arange(n) / 100.0, 9)
    a, v, p = (rng.normal(size=(n, 3)) * s for s in (1.0, 1e2, 1e5))
    a[0, 0], v[1, 1], p[2, 2] = 1e-7, -0.0, 1e17  # exponent forms and a signed zero
    return t, a, v, p, np.arange(n) // 7 - 1, (np.arange(n) % 3 == 0)


def test_csv_text_is_the_csv_writers():
    t, a, v, p, win, rest = _rows(1000, np.random.default_rng(3))
    ref = io.StringIO(newline="")
    w = csv.writer(ref)
    w.writerow(list(CSV_COLUMNS))
    for i in range(t.shape[0]):
        w.writerow([repr(float(t[i]))] + [repr(float(x)) for x in (*a[i], *v[i], *p[i])]
                   + [int(win[i]), int(rest[i])])
    got = io.StringIO(newline="")
    _write_csv(got, t, a, v, p, win, rest, chunk=64)
    assert got.getvalue() == ref.getvalue()


def test_tum_text_is_repr_joined(tmp_path):
    t, _, _, p, _, _ = _rows(300, np.random.default_rng(4))
    q = np.random.default_rng(5).normal(size=(300, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    write_tum(tmp_path / "x.tum", t, p, q)
    qn = quat_normalize(q)
    rows = np.concatenate([t[:, None], p, qn[:, 1:], qn[:, :1]], axis=1)
    want = "\n".join([TUM_HEADER] + [" ".join(repr(float(x)) for x in r) for r in rows]) + "\n"
    assert (tmp_path / "x.tum").read_text() == want
