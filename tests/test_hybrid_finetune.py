"""The default estimator's base chosen by validation, ``--no-mag``, ``--init MODEL`` fine-tuning and data mixes."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from _helpers import EARTH_UT, gentle_flight
from margnet.cli import main
from margnet.core.errors import ConfigError, DataError
from margnet.dataset import Dataset
from margnet.features import channels as ch
from margnet.features.bias import BaroConfig, BiasConfig, correct_channels
from margnet.nn import Estimator
from margnet.nn.hybrid import FILTER_ACC6, FILTER_ACC9, HybridConfig, HybridEstimator, base_candidates
from margnet.real.default import train_default

FILTERS6 = ["EKF", "GRD", "VQF", "EKF6", "GRD6", "VQF6"]




@pytest.fixture(scope="module")
def six(tmp_path_factory):
    """A tiny database -> datasets with the 9-axis channels only (``ds9``) and with all six filters (``ds6``,
    and ``ds6b``: the same scenarios split with another seed)."""
    from margnet.dataset import DatasetConfig, build_dataset
    from margnet.io.database import write_database

    d = tmp_path_factory.mktemp("hybrid6")
    rng = np.random.default_rng(9)
    scns = [gentle_flight(f"{i:03d}_s", 20.0, rng) for i in range(10)]
    write_database(d / "db.h5", scns, config={"test": True}, seed=9, earth_field_uT=EARTH_UT)
    build_dataset(d / "db.h5", d / "ds9.h5", DatasetConfig(), seed=1)
    build_dataset(d / "db.h5", d / "ds6.h5", DatasetConfig(filters=FILTERS6), seed=1)
    build_dataset(d / "db.h5", d / "ds6b.h5", DatasetConfig(filters=FILTERS6), seed=4)
    cfg = HybridConfig(epochs=2, eval_every=2, hidden=0)
    res = train_default(d / "ds6.h5", HybridConfig(epochs=2, eval_every=2, hidden=0, no_mag=True), seeds=(0,))
    res.model.save(d / "nomag.safetensors")
    return {"dir": d, "scns": scns, "cfg": cfg, "nomag": res, "model": d / "nomag.safetensors",
            **{k: d / f"{k}.h5" for k in ("ds9", "ds6", "ds6b")}}


def test_base_candidates_follow_the_dataset():
    nine = ["Acc", "Gyr", "Mag", "GRDq", "GRDa", "EKFq", "EKFa", "VQFq", "VQFa"]
    sixes = ["GRD6q", "GRD6a", "EKF6q", "EKF6a", "VQF6q", "VQF6a"]
    assert base_candidates(nine + sixes, HybridConfig()) == list(FILTER_ACC9)  # with Mag: the 9-axis filters
    assert base_candidates([t for t in nine if t != "Mag"] + sixes, HybridConfig()) == list(FILTER_ACC6)
    assert base_candidates(nine + sixes, HybridConfig(no_mag=True)) == list(FILTER_ACC6)
    assert base_candidates(["Acc", "Gyr", "EKF6q", "EKF6a"], HybridConfig()) == ["EKF6a"]
    with pytest.raises(DataError, match="--filters EKF,GRD,VQF,EKF6,GRD6,VQF6"):
        base_candidates(nine, HybridConfig(no_mag=True))
    with pytest.raises(ConfigError, match="magnetometer"):
        HybridConfig(no_mag=True, base="GRDa")
    with pytest.raises(ConfigError, match="magnetometer"):
        HybridConfig(no_mag=True, z_filter="EKFa")


def test_correct_channels_takes_6_axis_tokens(six):
    sc = Dataset.open(six["ds6"]).scenario(Dataset.open(six["ds6"]).split_names("test")[0])
    renamed = {"Acc": sc["Acc"], "Gyr": sc["Gyr"], "GRDq": sc["VQF6q"], "GRDa": sc["VQF6a"], "Baro": sc["Baro"]}
    for bias, baro in ((BiasConfig(), None), (BiasConfig(mode="zupt"), BaroConfig())):
        np.testing.assert_array_equal(correct_channels(sc, "VQF6a", 100.0, bias, baro),
                                      correct_channels(renamed, "GRDa", 100.0, bias, baro))
    with pytest.raises(ConfigError, match="GRD6a"):
        correct_channels(sc, "VQF6q", 100.0)


def test_auto_base_is_chosen_at_the_ridge_start_and_recorded(six):
    res = train_default(six["ds9"], six["cfg"], seeds=(0,))
    m = res.model
    sel = m.meta["selection"]["base"]
    assert sel["mode"] == "auto" and set(sel["candidates"]) == set(FILTER_ACC9)
    scores = {b: c["score"] for b, c in sel["candidates"].items()}
    assert sel["chosen"] == m.plan.base == min(scores, key=scores.get) and min(scores.values()) >= 1.0
    assert all(np.shape(c["errors_m"]) == (3, 3) for c in sel["candidates"].values())
    # then only the chosen base is trained: the same model as a fixed-base run on it
    fixed = train_default(six["ds9"], HybridConfig(epochs=2, eval_every=2, hidden=0, base=m.plan.base), seeds=(0,))
    np.testing.assert_array_equal(fixed.model.W, m.W)
    assert fixed.model.spec == m.spec and "base" not in fixed.model.meta["selection"]
    # the selection survives the model file (old files without it load too: tests/test_hybrid.py)
    p = six["dir"] / "auto.safetensors"
    m.save(p)
    assert Estimator.load(p).meta["selection"]["base"]["chosen"] == m.plan.base


def test_no_mag_model_reads_no_magnetometer_and_runs_on_a_log_without_one(six, tmp_path):
    m = six["nomag"].model
    assert m.plan.base in FILTER_ACC6 and not any(ch.needs_mag(t) for t in ch.parse(m.spec))
    assert m.meta["selection"]["base"]["mode"] == "auto"
    assert set(m.meta["selection"]["base"]["candidates"]) == set(FILTER_ACC6)
    assert m.z in ("learned", "EKF6a+baro")
    # margnet estimate on a log without a magnetometer (the 6-axis tokens do not need one)
    ds = Dataset.open(six["ds6"])
    name = ds.split_names("test")[0]
    sc = next(s for s in six["scns"] if s.name == name)
    log = tmp_path / "nomag.h5"
    with h5py.File(log, "w") as f:
        f["ts"], f["acc"], f["gyr"], f["baro"] = sc.marg.t_s, sc.marg.acc_mps2, sc.marg.gyr_rads, sc.marg.baro_m
    out = tmp_path / "est"
    assert main(["estimate", str(log), "--model", str(six["model"]), "--out", str(out), "--no-plot", "--reset",
                 "none"]) == 0
    with h5py.File(out / "estimate.h5") as f:
        meta = json.loads(f.attrs["meta"])
        assert meta["attitude"] == ch.filter_of(m.plan.base) and not meta["has_mag"]
        acc0 = f["acc_mps2"][()]
    # the dataset's channels (its 6-axis heading is the truth's at the first sample): X/Y turn with the heading,
    # the initial-state file's heading_rad column sets it
    yaw0 = float(ds.scenario(name)["ANGe"][0, 2])
    states = tmp_path / "s.csv"
    states.write_text(f"t_s,px,py,pz,vx,vy,vz,heading_rad\n0,0,0,0,{','.join(str(v) for v in sc.truth.vel_mps[0])},"
                      f"{yaw0!r}\n")
    out2 = tmp_path / "est2"
    assert main(["estimate", str(log), "--model", str(six["model"]), "--out", str(out2), "--no-plot",
                 "--init", str(states)]) == 0
    X = ds.arrays(m.spec, [name])[0]
    with h5py.File(out2 / "estimate.h5") as f:
        assert json.loads(f.attrs["meta"])["heading_rad"] == pytest.approx(yaw0)
        got = f["acc_mps2"][()]
    tol = 0.05 if m.plan.base.startswith("VQF") else 1e-6  # the log's rate noise moves VQF a little
    np.testing.assert_allclose(got, m.predict(X), rtol=0, atol=tol)
    assert np.abs(acc0[:, :2] - got[:, :2]).max() > 10 * tol or abs(yaw0) < 1e-3


def test_cli_no_mag_errors(six, tmp_path, capsys):
    out = tmp_path / "m.safetensors"
    assert main(["train", str(six["ds9"]), "--no-mag", "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "margnet dataset build" in err and "EKF,GRD,VQF,EKF6,GRD6,VQF6" in err
    assert main(["train", str(six["ds6"]), "--no-mag", "--inputs", "AccGyrMagGRDeIMUf", "--out", str(out)]) == 2
    assert "magnetometer" in capsys.readouterr().err


def test_init_fine_tunes_the_default_estimator_and_mixes_datasets(six, tmp_path, capsys):
    src = Estimator.load(six["model"])
    out, js = tmp_path / "ft.safetensors", tmp_path / "ft.json"
    rc = main(["train", str(six["ds6b"]), str(six["ds6"]), "--init", str(six["model"]), "--max-epochs", "2",
               "--repeats", "1", "--out", str(out), "--json", str(js), "--quiet"])
    text = capsys.readouterr().out
    assert rc == 0 and f"init {six['model']}" in text
    ft = Estimator.load(out)
    assert isinstance(ft, HybridEstimator) and ft.plan.base == src.plan.base and ft.plan.taus_s == src.plan.taus_s
    assert not any(ch.needs_mag(t) for t in ch.parse(ft.spec))  # --init from a --no-mag model keeps its inputs
    tr = ft.meta["training"]
    assert tr["init"]["model"] == str(six["model"]) and tr["init"]["base"] == src.plan.base
    assert len(tr["init"]["sha256"]) == 64 and tr["mix"][0]["path"] == str(six["ds6"])
    # the first dataset selects (its validation split) and gives the model's provenance; both train splits train
    assert ft.meta["dataset"]["path"] == str(six["ds6b"])
    n_tr = Dataset.open(six["ds6b"]).n_samples("train") + Dataset.open(six["ds6"]).n_samples("train")
    assert tr["samples"]["train"] == n_tr
    sel = ft.meta["selection"]
    assert sel["base"]["mode"] == "init" and {"init", "ridge", "start"} <= set(sel)
    # the start candidate: per axis the source model's row, or the new ridge's where that scores better
    assert sel["start"] == ["ridge" if r < i else "init" for i, r in zip(sel["init"], sel["ridge"], strict=True)]
    cand0 = [c for c in sel["seeds"]["0"]["candidates"] if c[0] == 0 and c[1] == 0.0][0]
    k = 2 if ft.plan.baro else 3  # (a barometric Z is scored with the baro path, the start's Z without)
    assert cand0[2][:k] == pytest.approx(np.minimum(sel["init"], sel["ridge"])[:k], rel=1e-12)
    assert json.loads(js.read_text())["estimator"] == "hybrid"
    # a dataset lacking the model's base channels is one line
    assert main(["train", str(six["ds9"]), "--init", str(six["model"]), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--init" in err and src.plan.base[:-1] in err
    # paper-network flags do not go with a default-estimator model
    assert main(["train", str(six["ds6"]), "--init", str(six["model"]), "--arch", "cfnn1", "--out", str(out)]) == 2
    assert "default estimator" in capsys.readouterr().err


def test_init_same_data_same_start(six):
    # fine-tuning on the data it was trained on: epoch 0 is the source model, exactly
    src = six["nomag"].model
    res = train_default(six["ds6"], HybridConfig(epochs=1, eval_every=1, hidden=0), seeds=(0,), init=src)
    snaps0 = [c for c in res.fit.best.scores if c[0] == 0]
    assert len(snaps0) == 1
    sel = res.model.meta["selection"]
    if res.fit.best.best_epoch == 0:
        for j, w in enumerate(sel["start"]):
            if w == "init":
                np.testing.assert_array_equal(res.model.W[j], src.W[j])
    with pytest.raises(DataError, match="paper network"):
        train_default(six["ds6"], HybridConfig(epochs=1), init=_network(six))


def _network(six):
    from margnet.nn import train

    ds = Dataset.open(six["ds6"])
    spec = "AccGyrVQF6aIMUf"
    return train(ds.table(spec, "train"), ds.table(spec, "validation"), arch="cfnn1", hidden=3, epochs=3).model


def test_init_fine_tunes_a_paper_network(six, tmp_path, capsys):
    base = tmp_path / "net.safetensors"
    assert main(["train", str(six["ds6"]), "--arch", "cfnn1", "--hidden", "3", "--inputs", "AccGyrVQF6aIMUf",
                 "--init", "glorot", "--max-epochs", "3", "--out", str(base), "--quiet"]) == 0  # the old meaning
    capsys.readouterr()
    src = Estimator.load(base)
    assert src.meta["training"]["config"]["init"] == "glorot"
    out = tmp_path / "ft.safetensors"
    assert main(["train", str(six["ds6b"]), "--init", str(base), "--max-epochs", "2", "--out", str(out),
                 "--quiet"]) == 0
    capsys.readouterr()
    ft = Estimator.load(out)
    assert ft.spec == src.spec and ft.arch == src.arch and ft.n_params == src.n_params
    assert ft.in_scale.to_dict() == src.in_scale.to_dict() and ft.out_scale.to_dict() == src.out_scale.to_dict()
    assert ft.meta["training"]["init"]["model"] == str(base)
    assert not np.array_equal(ft.net.get_flat(), src.net.get_flat())
    # the fit continues from the weights: one epoch of Adam moves them little compared with a fresh start
    from margnet.nn import fit

    ds = Dataset.open(six["ds6b"])
    tr, va = ds.table(src.spec, "train"), ds.table(src.spec, "validation")
    cont, _ = fit(tr, va, None, init=src, seed=0)
    d_cont = np.abs(cont.net.get_flat() - src.net.get_flat()).max()
    assert d_cont < np.abs(src.net.get_flat()).max()
    for args, msg in (
        (["--inputs", "AccGyrGRD6aIMUf"], "keeps its inputs"),
        (["--hidden", "5"], "keeps its hidden"),
        (["--no-scaling"], "scaling"),
        (["--no-baro"], "--no-baro"),
    ):
        assert main(["train", str(six["ds6"]), "--init", str(base), *args, "--out", str(out)]) == 2, args
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and msg in err, (args, err)
    assert main(["train", str(six["ds9"]), "--init", str(base), "--out", str(out)]) == 2  # no VQF6a there
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "lacks channel 'VQF6a'" in err
    assert main(["train", str(six["ds6"]), "--init", str(tmp_path / "nope.safetensors"), "--out", str(out)]) == 2
    assert "neither a model file nor a weight initialisation" in capsys.readouterr().err


def test_validation_dataset_selects_and_scores(six, tmp_path, capsys):
    # train on one dataset's train split, select on another's validation split (sim data, real flights)
    out, js = tmp_path / "v.safetensors", tmp_path / "v.json"
    assert main(["train", str(six["ds6"]), "--validation", str(six["ds6b"]), "--no-mag", "--max-epochs", "2",
                 "--repeats", "1", "--out", str(out), "--json", str(js), "--quiet"]) == 0
    capsys.readouterr()
    m = Estimator.load(out)
    assert m.meta["dataset"]["path"] == str(six["ds6b"])  # the selecting dataset: channels, flight splits
    assert [d["path"] for d in m.meta["training"]["mix"]] == [str(six["ds6"])]
    assert m.meta["training"]["samples"] == {"train": Dataset.open(six["ds6"]).n_samples("train"),
                                             "validation": Dataset.open(six["ds6b"]).n_samples("validation")}
    # the scored test split is the selecting dataset's: margnet evaluate on it gives the same numbers
    ev = tmp_path / "ev.json"
    assert main(["evaluate", str(six["ds6b"]), str(out), "--split", "test", "--json", str(ev)]) == 0
    got = json.loads(ev.read_text())
    want = json.loads(js.read_text())["pos_err_m"]["test"]
    for h in ("5", "10", "15"):
        assert got["model"]["pos_err_m"][h] == pytest.approx(want[h], rel=1e-9)
    assert {"EKF6a", "GRD6a", "VQF6a", "EKF6a+bias"} <= set(got["baselines"])  # the 6-axis rows of evaluate
    # a paper network the same way
    net = tmp_path / "n.safetensors"
    assert main(["train", str(six["ds6"]), "--validation", str(six["ds6b"]), "--arch", "cfnn1", "--hidden", "2",
                 "--inputs", "AccGyrEKF6aIMUf", "--max-epochs", "2", "--out", str(net), "--quiet"]) == 0
    assert Estimator.load(net).meta["dataset"]["path"] == str(six["ds6b"])


def test_a_cfnn_whose_axes_all_fall_back_is_dropped():
    from margnet.core.records import ChannelTable
    from margnet.metrics.integration import WindowConfig
    from margnet.nn.hybrid_train import fit_hybrid
    from margnet.real.default import position_score
    from test_hybrid import _tables

    tables, truth = _tables(shuffle_axes=(0, 1, 2), lagged=())  # nothing to learn on any axis
    spec = "AccGyrGRDqGRDaIMUf"
    rng = np.random.default_rng(0)
    t2 = {k: ChannelTable(X=np.hstack([t.X, rng.normal(size=(t.n, 4))]), Y=t.Y, seg=t.seg, columns=ch.columns(spec),
                          units=["1"] * ch.dim(spec), spec=spec, rate_hz=t.rate_hz, split=t.split,
                          scenarios=t.scenarios) for k, t in tables.items()}
    va = t2["validation"]
    score = position_score(truth, va.scenarios, va.seg, WindowConfig(horizons_s=(2.0, 4.0), n_windows=40))
    cfg = HybridConfig(hidden=3, epochs=2, eval_every=1, bias=BiasConfig(mode="off"), gate=0.0)
    m = fit_hybrid(t2["train"], va, score, cfg, seeds=(0,)).model
    assert m.fallback and m.gain == 0.0 and m.cfnn is None and m.spec == "AccGyrGRDqGRDa" and m.n_params == 15


def test_state_file_heading_column(tmp_path):
    from margnet.real.estimate import read_states

    f = tmp_path / "s.csv"
    f.write_text("t_s,px,py,pz,vx,vy,vz,heading_rad\n0,0,0,0,0,0,0,1.5\n2,1,2,3,0,0,0,1.4\n")
    st = read_states(f, with_heading=True)
    assert [s[3] for s in st] == [1.5, 1.4] and len(read_states(f)[0]) == 3
    f.write_text("t_s,px,py,pz,vx,vy,vz\n0,0,0,0,0,0,0\n")
    assert read_states(f, with_heading=True)[0][3] is None
    f.write_text("t_s,px,py,pz,vx,vy,vz,heading_rad\n0,0,0,0,0,0,0\n")
    with pytest.raises(DataError, match="need 8 finite values"):
        read_states(f)
    f.write_text("t_s,px,py,pz,vx,vy,vz,yaw\n0,0,0,0,0,0,0,1\n")
    with pytest.raises(DataError, match="optionally ,heading_rad"):
        read_states(f)
