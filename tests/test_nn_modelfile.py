"""Model files: round trip, byte-identical writes, and one-line errors for every kind of mismatch."""

from __future__ import annotations

import json

import numpy as np
import pytest
from safetensors.numpy import load_file, save_file

from margnet.core.errors import DataError, ModelFileError
from margnet.nn import Estimator, MinMax, Network, architecture, initialize
from margnet.nn.modelfile import META_KEY


def make_estimator(rng, arch="cfnn2", h=5, n_ch=4):
    a = architecture(arch, h)
    X = rng.normal(size=(200, n_ch)) * np.arange(1, n_ch + 1)
    X[:, -1] = 2.5  # a constant channel: removed by removeconstantrows
    Y = rng.normal(size=(200, 3)) * 4
    s_in, s_out = MinMax.fit(X), MinMax.fit(Y, remove_constant=False)
    net = Network(a, s_in.n_kept * len(a.delays), 3)
    initialize(net, np.tile([-1.0, 1.0], (net.n_in, 1)), 0)
    cols = [f"c{i}" for i in range(n_ch)]
    return Estimator(net, s_in, s_out, "TestSpec", cols, {"training": {"seed": 0}}), X


@pytest.mark.parametrize("arch", ["cfnn1", "cfnn2", "ftdnn"])
def test_roundtrip_predicts_identically(rng, tmp_path, arch):
    est, X = make_estimator(rng, arch)
    seg = np.repeat([0, 1], 100)
    p = est.save(tmp_path / "m.safetensors")
    back = Estimator.load(p)
    assert back.arch == est.arch and back.columns == est.columns and back.spec == "TestSpec"
    assert back.meta["training"] == {"seed": 0} and back.meta["code_version"]
    np.testing.assert_array_equal(back.predict(X, seg), est.predict(X, seg))
    # folding mapminmax into the weights changes nothing but rounding
    np.testing.assert_allclose(est.predict(X, seg), est.predict_reference(X, seg), rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(est.predict(X, seg, dtype=np.float32), est.predict(X, seg), rtol=1e-4, atol=1e-4)


def test_same_content_same_bytes(rng, tmp_path):
    est, _ = make_estimator(rng)
    a, b = est.save(tmp_path / "a.safetensors"), est.save(tmp_path / "b.safetensors")
    assert a.read_bytes() == b.read_bytes()


def test_ftdnn_predictions_respect_scenarios(rng):
    est, X = make_estimator(rng, "ftdnn")
    seg = np.repeat([0, 1], 100)
    whole = est.predict(X, seg)
    second = est.predict(X[100:], None)  # a scenario alone: its start repeats its first sample
    np.testing.assert_allclose(whole[100:], second, rtol=1e-12)
    assert not np.allclose(est.predict(X, None)[100:103], second[:3])  # without seg the delays leak


def test_predict_rejects_bad_inputs(rng):
    est, X = make_estimator(rng)
    with pytest.raises(DataError, match=r"expects \(N, 4\) inputs"):
        est.predict(X[:, :3])
    X[5, 1] = np.nan
    with pytest.raises(DataError, match="non-finite"):
        est.predict(X)


def _rewrite(src, dst, tensors=None, meta_edit=None, raw_meta=None):
    t = load_file(str(src))
    from safetensors import safe_open

    with safe_open(str(src), framework="numpy") as f:
        meta = json.loads(f.metadata()[META_KEY])
    if tensors is not None:
        tensors(t)
    if meta_edit is not None:
        meta_edit(meta)
    save_file(t, str(dst), metadata={META_KEY: raw_meta if raw_meta is not None else json.dumps(meta)})
    return dst


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        ({"tensors": lambda t: t.pop("LW3_2")}, "tensors do not match the architecture"),
        ({"tensors": lambda t: t.update(IW1=np.zeros((5, 2)))}, "tensor IW1 has shape"),
        ({"tensors": lambda t: t.update(b1=t["b1"].astype(np.float32))}, "tensor b1 is float32"),
        ({"tensors": lambda t: t["b2"].__setitem__(0, np.inf)}, "non-finite"),
        ({"meta_edit": lambda m: m.update(format="other/9")}, "unsupported model format"),
        ({"meta_edit": lambda m: m["arch"].update(hidden=[5, 6])}, "not a valid cfnn2"),
        ({"meta_edit": lambda m: m["arch"].update(name="lstm")}, "unknown architecture"),
        ({"meta_edit": lambda m: m["scaling"]["input"].update(keep=[0, 1])}, "lengths differ"),
        ({"meta_edit": lambda m: m.update(n_in=7)}, "input scaling covers 4 channels but n_in is 7"),
        ({"meta_edit": lambda m: m.update(parameters=12)}, "metadata says 12 parameters"),
        ({"meta_edit": lambda m: m.pop("scaling")}, "metadata lacks or garbles"),
        ({"raw_meta": "{not json"}, "not valid JSON"),
    ],
)
def test_mismatched_files_are_rejected_in_one_line(rng, tmp_path, edit, message):
    est, _ = make_estimator(rng)
    good = est.save(tmp_path / "good.safetensors")
    bad = _rewrite(good, tmp_path / "bad.safetensors", **edit)
    with pytest.raises(ModelFileError, match=message) as ei:
        Estimator.load(bad)
    assert "\n" not in str(ei.value) and str(bad) in str(ei.value)


def test_not_a_model_file(tmp_path):
    with pytest.raises(ModelFileError, match="not found"):
        Estimator.load(tmp_path / "missing.safetensors")
    junk = tmp_path / "junk.safetensors"
    junk.write_bytes(b"\x00\x01garbage" * 10)
    with pytest.raises(ModelFileError, match="not a readable safetensors"):
        Estimator.load(junk)
    plain = tmp_path / "plain.safetensors"
    save_file({"w": np.zeros(3)}, str(plain))
    with pytest.raises(ModelFileError, match="no 'margnet' metadata"):
        Estimator.load(plain)


def test_dataset_channel_check(rng):
    est, _ = make_estimator(rng)
    est.check_columns(["c0", "c1", "c2", "c3"])
    with pytest.raises(ModelFileError, match="trained on columns"):
        est.check_columns(["c0", "c1", "c3", "c2"], "ds.h5")
