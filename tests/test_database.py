"""Database file: round trip, determinism, layout contract, validation of bad input."""

from __future__ import annotations

import h5py
import numpy as np
import pytest

from margnet.core.errors import DataError
from margnet.core.frames import quat_from_euler
from margnet.core.records import MargRecord, Scenario, TruthRecord
from margnet.io.database import FORMAT, SENSOR_FIELDS, TRUTH_FIELDS, open_database, write_database


def _scenario(i: int, kind: str = "hover", n: int = 200, rate: float = 1000.0, seed: int = 0) -> Scenario:
    r = np.random.default_rng(seed + i)
    t = np.arange(n) / rate
    rpy = r.normal(size=(n, 3)) * 0.1
    truth = TruthRecord(
        t_s=t, pos_m=r.normal(size=(n, 3)), vel_mps=r.normal(size=(n, 3)), acc_mps2=r.normal(size=(n, 3)),
        quat_wxyz=quat_from_euler(rpy), gyr_rads=r.normal(size=(n, 3)), sf_mps2=r.normal(size=(n, 3)),
        mag_uT=r.normal(size=(n, 3)), joints=np.column_stack([r.normal(size=(n, 3)), rpy]), rate_hz=rate)
    marg = MargRecord(t_s=t, acc_mps2=r.normal(size=(n, 3)), gyr_rads=r.normal(size=(n, 3)),
                      mag_uT=r.normal(size=(n, 3)), baro_m=r.normal(size=n), rate_hz=rate)
    return Scenario(name=f"{i:03d}_{kind}", kind=kind, truth=truth, marg=marg,
                    meta={"seed": 1000 + i, "tracking_rms": {"x": 0.001 * i}, "dist": bool(i % 2)})


def test_roundtrip_layout_and_bytes(tmp_path):
    scs = [_scenario(0), _scenario(1, "loop", n=150)]
    a, b = tmp_path / "a.h5", tmp_path / "b.h5"
    cfg = {"scale": "quick", "nested": {"k": [1, 2]}}
    write_database(a, scs, cfg, seed=7, earth_field_uT=[0.0, 21.8, -42.8])
    write_database(b, scs, cfg, seed=7, earth_field_uT=[0.0, 21.8, -42.8])
    assert a.read_bytes() == b.read_bytes()  # no timestamps, canonical JSON attributes

    with h5py.File(a) as f:  # the documented layout, independent of our reader
        assert f.attrs["format"] == FORMAT
        assert list(f["scenarios"]) == ["000_hover", "001_loop"]
        g = f["scenarios/001_loop"]
        assert g.attrs["kind"] == "loop" and g.attrs["duration_s"] == pytest.approx(0.15)
        for key in ["t_s", *TRUTH_FIELDS, *SENSOR_FIELDS]:
            assert "unit" in g[key].attrs and g[key].dtype == np.float64
        assert g["sensors/baro_m"].shape == (150,)

    with open_database(a) as db:
        assert db.names == ["000_hover", "001_loop"] and len(db) == 2
        assert db.attrs["config"] == cfg and db.attrs["seed"] == 7 and db.rate_hz == 1000.0
        assert db.attrs["earth_field_uT"] == [0.0, 21.8, -42.8]
        assert db.attrs["duration_s"] == pytest.approx(0.35)
        sc = db.load("001_loop")
        np.testing.assert_array_equal(sc.truth.sf_mps2, scs[1].truth.sf_mps2)
        np.testing.assert_array_equal(sc.marg.baro_m, scs[1].marg.baro_m)
        np.testing.assert_array_equal(sc.truth.joints, scs[1].truth.joints)
        assert sc.meta["seed"] == 1001 and sc.meta["tracking_rms"] == {"x": 0.001} and sc.meta["dist"] is True
        assert db.meta("000_hover")["kind"] == "hover"
        np.testing.assert_array_equal(db.array("000_hover", "truth/acc_mps2"), scs[0].truth.acc_mps2)
        with pytest.raises(DataError, match="no scenario 'nope'"):
            db.load("nope")


@pytest.mark.parametrize("mutate, msg", [
    (lambda s: s.truth.acc_mps2.__setitem__((5, 1), np.nan), "truth/acc_mps2 holds non-finite"),
    (lambda s: setattr(s.marg, "gyr_rads", s.marg.gyr_rads[:-1]), "sensors/gyr_rads has shape"),
    (lambda s: setattr(s.marg, "mag_uT", None), "magnetometer and barometer"),
    (lambda s: s.truth.t_s.__setitem__(3, 0.0), "not strictly increasing"),
    (lambda s: setattr(s.marg, "rate_hz", 500.0), "differs from the database"),
])
def test_write_rejects_bad_scenarios(tmp_path, mutate, msg):
    sc = _scenario(0)
    mutate(sc)
    out = tmp_path / "db.h5"
    with pytest.raises(DataError, match=msg):
        write_database(out, [sc], {}, 1)
    assert not out.exists() and not list(tmp_path.iterdir())  # atomic: no partial file left


def test_write_rejects_order_duplicates_empty(tmp_path):
    with pytest.raises(DataError, match="duplicate"):
        write_database(tmp_path / "d.h5", [_scenario(0), _scenario(0)], {}, 1)
    with pytest.raises(DataError, match="sorts before"):
        write_database(tmp_path / "d.h5", [_scenario(1), _scenario(0)], {}, 1)
    with pytest.raises(DataError, match="no scenarios"):
        write_database(tmp_path / "d.h5", [], {}, 1)
    assert not list(tmp_path.iterdir())


def test_open_rejects_bad_files(tmp_path):
    with pytest.raises(DataError, match="not found"):
        open_database(tmp_path / "missing.h5")
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"\x89HDF junk")
    with pytest.raises(DataError, match="junk.h5: not a readable HDF5"):
        open_database(junk)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f.attrs["format"] = "something-else"
    with pytest.raises(DataError, match="not a margnet database"):
        open_database(other)
    a = write_database(tmp_path / "a.h5", [_scenario(0)], {}, 1)
    b = write_database(tmp_path / "b.h5", [_scenario(0)], {}, 1)
    with h5py.File(a, "a") as f:
        del f["scenarios/000_hover/sensors/mag_uT"]
    with h5py.File(b, "a") as f:
        f["scenarios/000_hover/truth/gyr_rads"][7, 0] = np.inf
    with open_database(a) as db, pytest.raises(DataError, match="missing dataset '/scenarios/000_hover/sensors/mag"):
        db.load("000_hover")
    with open_database(b) as db, pytest.raises(DataError, match="b.h5: scenario '000_hover': truth/gyr_rads holds"):
        db.load("000_hover")
