"""Betaflight blackbox logs: the CSV written by ``blackbox_decode`` and ``.bbl`` / ``.bfl`` files.

Conversions to SI (what the firmware logs, ``blackbox.c`` / blackbox-tools ``parser.c``):

* ``time`` (us) -> s (x 1e-6); blackbox_decode writes ``time (us)`` (or ``(ms)``, ``(s)``).
* ``gyroADC[i]``: Betaflight logs ``gyro.gyroADCf`` in deg/s and writes the header
  ``gyro_scale`` = 0x3f800000 (1.0 as float bits, deg/s per LSB); rad/s = raw x gyro_scale
  x pi/180. Baseflight logs (``Firmware type:Baseflight``) carry a rad/us scale instead:
  rad/s = raw x gyro_scale x 1e6 (blackbox-tools' rule). With ``blackbox_high_resolution:1``
  (Betaflight 4.4+) the gyro is logged x10, so it is divided by 10 (also for columns that
  blackbox_decode already converted to deg/s or rad/s: it does not know that flag).
* ``accSmooth[i]`` in counts of ``acc_1G`` per g (header ``acc_1G``): m/s^2 = raw / acc_1G
  x 9.81 (:data:`margnet.core.frames.GRAVITY_MPS2`, so a level board at rest reads +9.81);
  columns already in ``(g)`` are x 9.81, ``(m/s/s)`` are rescaled by 9.81 / 9.80665.
* ``magADC[i]`` is in raw sensor counts with no scale in the header; counts x
  :attr:`BetaflightConfig.mag_scale_uT_per_lsb` (default 100/1090 uT per count: HMC5883L,
  the paper's magnetometer, at its +-1.3 Ga default gain). Only the field direction matters
  to the rough estimator; set the scale for other magnetometers.
* ``BaroAlt`` in cm -> m (x 0.01); ``BaroAlt (m)`` / ``(ft)`` columns are converted.

Axes: Betaflight's board frame (after ``align_board_*`` / sensor alignment) is already our
body FLU (x forward, y left, z up), so the mapping is the identity (override with
:attr:`BetaflightConfig.axes` for a board mounted without alignment). Evidence from the
firmware source (``src/main/flight/imu.c``, ``sensors/acceleration.c``, SITL ``sitl.c``):
the accelerometer calibration expects ``+acc_1G`` on Z when level (z up); the Mahony filter
uses the earth frame x = magnetic north ("reference mag field vector heading due North in EF
(bx; 0; 0)") and z = up (gravity error against ``rMat[2]``), i.e. NWU, with yaw
= -atan2(R10, R00) the clockwise compass heading of body x (x forward); a right-handed frame
with x forward and z up has y left. The SITL maps an FRD simulator gyro with
``x, -y, -z`` (FRD -> FLU). Positive Betaflight pitch rate is therefore nose down, as for FLU.

The ``.headers.csv`` written beside a decoded CSV (``LOG.01.csv`` -> ``LOG.01.headers.csv``,
rows ``name,value`` with an optional ``Field,Value`` title row) or a text file of ``H name:value``
lines supplies ``acc_1G``, ``gyro_scale``, ``Firmware type``, ``blackbox_high_resolution``.
``.bbl`` / ``.bfl`` files are parsed with ``orangebox`` (all logs in a file, one record each).
"""

from __future__ import annotations

import contextlib
import csv
import logging
import re
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from margnet.core.errors import DataError
from margnet.core.frames import GRAVITY_MPS2
from margnet.core.records import MargRecord
from margnet.io.generic import axes_matrix, check_columns_finite, check_line_end, check_marg, loadtxt
from margnet.io.limits import PlausibilityLimits, resolve_limits

#: first header line of every blackbox log (also the separator between logs of one file)
LOG_START = b"H Product:Blackbox flight data recorder by Nicholas Sherlock"
#: blackbox_decode's g (ACCELERATION_DUE_TO_GRAVITY in blackbox-tools units.h)
BLACKBOX_DECODE_G = 9.80665
_COL = re.compile(r"^\s*(?P<name>[^()]+?)\s*(?:\((?P<unit>[^()]*)\))?\s*$")


@dataclass
class BetaflightConfig:
    """Scale factors and options of the Betaflight readers (``[betaflight]`` table of a mapping file).

    ``acc_1G`` (counts per g) and ``gyro_scale`` (deg/s per count) override the log header
    when non-zero; ``mag_scale_uT_per_lsb`` converts ``magADC`` counts to uT; ``axes`` maps
    the board axes to body FLU (identity for an aligned Betaflight board).
    """

    acc_1G: int = 0
    gyro_scale: float = 0.0
    mag_scale_uT_per_lsb: float = 100.0 / 1090.0
    axes: list[str] = field(default_factory=lambda: ["x", "y", "z"])
    use_mag: bool = True
    use_baro: bool = True
    check_units: bool = True
    max_gap_factor: float = 20.0


# --- headers ----------------------------------------------------------------------------
def read_headers(path) -> dict[str, str]:
    """Header ``name -> value`` (strings) from a ``.headers.csv`` or a file of ``H name:value`` lines."""
    p = Path(path)
    try:
        text = p.read_bytes()
    except OSError as e:
        raise DataError(f"cannot read blackbox headers ({e.strerror})", p) from None
    out: dict[str, str] = {}
    if text.startswith(b"H "):
        # raw blackbox header lines (a .bbl itself or a text dump): stop at the first frame byte
        for line in text.split(b"\n"):
            if not line.startswith(b"H "):
                break
            name, sep, value = line[2:].decode("ascii", "replace").partition(":")
            if sep:
                out[name.strip()] = value.strip()
        return out
    try:
        rows = list(csv.reader(text.decode("utf-8-sig").splitlines()))
    except (UnicodeDecodeError, csv.Error) as e:
        raise DataError(f"not a blackbox headers CSV ({e})", p) from None
    for row in rows:
        if len(row) < 2 or (row[0].strip().lower(), row[1].strip().lower()) == ("field", "value"):
            continue
        out[row[0].strip()] = ",".join(row[1:]).strip()
    if not out:
        raise DataError("no header rows (expected 'name,value' lines)", p)
    return out


def headers_path_for(csv_path) -> Path | None:
    """The headers file written beside a decoded CSV, if any (``X.csv`` -> ``X.headers.csv``)."""
    p = Path(csv_path)
    for cand in (p.with_name(p.stem + ".headers.csv"), p.with_name(p.stem + ".headers.txt")):
        if cand.is_file():
            return cand
    return None


def _float_from_bits(v) -> float:
    """A header float written as its IEEE-754 bits (``0x3f800000``), as text or as orangebox's int."""
    if isinstance(v, (int, np.integer)):
        return struct.unpack("<f", struct.pack("<I", int(v) & 0xFFFFFFFF))[0]
    s = str(v).strip()
    if s.lower().startswith("0x"):
        return struct.unpack("<f", struct.pack("<I", int(s, 16) & 0xFFFFFFFF))[0]
    return float(s)


def _scales(headers: dict, cfg: BetaflightConfig, path, need_acc: bool, need_gyr: bool) -> tuple[float, float, float]:
    """(acc counts per g, gyro rad/s per count, high-resolution divisor) from config or headers."""
    acc_1g = float(cfg.acc_1G)
    if acc_1g <= 0 and need_acc:
        if "acc_1G" not in headers:
            raise DataError("accSmooth is in raw counts but no acc_1G header was found (give the .headers.csv "
                            "beside the CSV or set betaflight.acc_1G in the mapping)", path)
        try:
            acc_1g = float(headers["acc_1G"])
        except (TypeError, ValueError):
            raise DataError(f"header acc_1G: not a number ({headers['acc_1G']!r})", path) from None
        if acc_1g <= 0:
            raise DataError(f"header acc_1G: must be positive, got {acc_1g}", path)
    gyro = float(cfg.gyro_scale) * np.pi / 180.0
    if cfg.gyro_scale <= 0 and need_gyr:
        if "gyro_scale" not in headers:
            raise DataError("gyroADC is in raw counts but no gyro_scale header was found (give the .headers.csv "
                            "beside the CSV or set betaflight.gyro_scale in the mapping)", path)
        try:
            g = _float_from_bits(headers["gyro_scale"])
        except (TypeError, ValueError, struct.error):
            raise DataError(f"header gyro_scale: not a float ({headers['gyro_scale']!r})", path) from None
        if not np.isfinite(g) or g <= 0:
            raise DataError(f"header gyro_scale: must be positive, got {g}", path)
        # blackbox-tools parser.c: only Baseflight writes rad/us per count, the others deg/s per count
        baseflight = str(headers.get("Firmware type", "")).strip().lower() == "baseflight"
        gyro = g * 1e6 if baseflight else g * np.pi / 180.0
    try:
        hires = 10.0 if int(float(str(headers.get("blackbox_high_resolution", 0)))) > 0 else 1.0
    except ValueError:
        hires = 1.0
    return acc_1g, gyro, hires


# --- conversion -------------------------------------------------------------------------
def _to_record(cols: dict[str, tuple[np.ndarray, str]], headers: dict, cfg: BetaflightConfig, path,
               source: str, limits: PlausibilityLimits | None = None) -> MargRecord:
    """SI record from Betaflight fields ``name -> (values, unit)`` (unit "" = as logged)."""
    for req in ("time", "gyroADC[0]", "gyroADC[1]", "gyroADC[2]", "accSmooth[0]", "accSmooth[1]", "accSmooth[2]"):
        if req not in cols:
            raise DataError(f"missing column {req!r} (is the accelerometer / gyro logged? "
                            f"fields: {', '.join(list(cols)[:10])})", path)
    n = cols["time"][0].size
    if n < 10:  # before anything indexes the first sample (an empty table: a header without rows)
        raise DataError(f"time: only {n} samples (need at least 10)", path)
    for name, (v, _u) in cols.items():
        check_columns_finite(name, v, path)
    t_raw, t_unit = cols["time"]
    tf = {"": 1e-6, "us": 1e-6, "ms": 1e-3, "s": 1.0}.get(t_unit.lower())
    if tf is None:
        raise DataError(f"time ({t_unit}): unknown time unit", path)
    t = t_raw * tf
    acc_u = cols["accSmooth[0]"][1].lower()
    gyr_u = cols["gyroADC[0]"][1].lower()
    acc_1g, gyro_scale, hires = _scales(headers, cfg, path, need_acc=acc_u in ("", "raw"),
                                        need_gyr=gyr_u in ("", "raw"))
    acc = np.column_stack([cols[f"accSmooth[{i}]"][0] for i in range(3)])
    acc_f = {"": GRAVITY_MPS2 / max(acc_1g, 1e-300), "raw": GRAVITY_MPS2 / max(acc_1g, 1e-300),
             "g": GRAVITY_MPS2, "m/s/s": GRAVITY_MPS2 / BLACKBOX_DECODE_G,
             "m/s2": GRAVITY_MPS2 / BLACKBOX_DECODE_G}.get(acc_u)
    if acc_f is None:
        raise DataError(f"accSmooth[0] ({acc_u}): unknown acceleration unit", path)
    gyr = np.column_stack([cols[f"gyroADC[{i}]"][0] for i in range(3)])
    gyr_f = {"": gyro_scale, "raw": gyro_scale, "deg/s": np.pi / 180.0, "rad/s": 1.0}.get(gyr_u)
    if gyr_f is None:
        raise DataError(f"gyroADC[0] ({gyr_u}): unknown rotation unit", path)
    C = axes_matrix(cfg.axes, "betaflight.axes", path)
    acc = (acc * acc_f) @ C.T
    gyr = (gyr * (gyr_f / hires)) @ C.T
    mag = None
    if cfg.use_mag and all(f"magADC[{i}]" in cols for i in range(3)):
        raw = np.column_stack([cols[f"magADC[{i}]"][0] for i in range(3)])
        # a log with the field but no magnetometer holds zeros; treat it as IMU-only
        if np.any(raw != 0):
            mag = (raw * cfg.mag_scale_uT_per_lsb) @ C.T
    baro = None
    if cfg.use_baro and "BaroAlt" in cols:
        b, bu = cols["BaroAlt"]
        bf = {"": 0.01, "cm": 0.01, "m": 1.0, "ft": 0.3048}.get(bu.lower())
        if bf is None:
            raise DataError(f"BaroAlt ({bu}): unknown height unit", path)
        if np.any(b != b[0]):
            baro = b * bf
    med = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    rec = MargRecord(t_s=t, acc_mps2=acc, gyr_rads=gyr, mag_uT=mag, rate_hz=1.0 / med if med > 0 else 0.0,
                     baro_m=baro, source=source)
    names = {"time": "time", "acc": "accSmooth[0],accSmooth[1],accSmooth[2]",
             "gyr": "gyroADC[0],gyroADC[1],gyroADC[2]", "mag": "magADC[0],magADC[1],magADC[2]", "baro": "BaroAlt"}
    # magADC counts have no logged scale, so the |mag| magnitude test would only test our guess
    return check_marg(rec, path, names, check_units=cfg.check_units, max_gap_factor=cfg.max_gap_factor,
                      mag_magnitude=False, limits=limits, axes={"acc": C, "gyr": C, "mag": C})


_FIELDS = ("time", "gyroADC[0]", "gyroADC[1]", "gyroADC[2]", "accSmooth[0]", "accSmooth[1]", "accSmooth[2]",
           "magADC[0]", "magADC[1]", "magADC[2]", "BaroAlt")


def is_blackbox_csv(header_line: str) -> bool:
    """True for the first line of a CSV written by blackbox_decode."""
    names = [_COL.match(c).group("name") if _COL.match(c) else c.strip() for c in header_line.split(",")]
    return "loopIteration" in names and "time" in names and any(n.startswith("gyroADC[") for n in names)


def read_betaflight_csv(path, cfg: BetaflightConfig | None = None, headers=None, *,
                        limits: PlausibilityLimits | None = None, spikes: str | None = None) -> MargRecord:
    """Read a blackbox_decode CSV (``loopIteration, time (us), ..., gyroADC[0], ...``) into SI / FLU.

    Parameters
    ----------
    path : path-like
        The decoded CSV.
    cfg : BetaflightConfig, optional
        Scale overrides and options.
    headers : dict or path-like, optional
        Log header (``acc_1G``, ``gyro_scale``, ...) as a dict or a headers file; default
        the ``.headers.csv`` beside ``path`` (needed when acc/gyro columns are raw counts).
    limits, spikes : per-sample plausibility limits and spike mode (:mod:`margnet.io.limits`).
    """
    p = Path(path)
    cfg = cfg or BetaflightConfig()
    lim = resolve_limits(limits, spikes)
    if not p.is_file():
        raise DataError("log file not found", p)
    try:
        with open(p, encoding="utf-8-sig", newline="") as fh:
            first = fh.readline()
    except (OSError, UnicodeDecodeError) as e:
        raise DataError(f"cannot read CSV ({e})", p) from None
    if not is_blackbox_csv(first):
        raise DataError("not a blackbox_decode CSV (no loopIteration / time / gyroADC columns)", p)
    if headers is None:
        hp = headers_path_for(p)
        hdr = read_headers(hp) if hp is not None else {}
    elif isinstance(headers, dict):
        hdr = dict(headers)
    else:
        hdr = read_headers(headers)
    cols = [c.strip() for c in next(csv.reader([first], skipinitialspace=True))]
    where: dict[str, tuple[int, str]] = {}
    for i, c in enumerate(cols):
        m = _COL.match(c)
        if m and m.group("name") in _FIELDS and m.group("name") not in where:
            where[m.group("name")] = (i, (m.group("unit") or "").strip())
    order = list(where)
    check_line_end(p)
    try:
        data = loadtxt(p, delimiter=",", skiprows=1, usecols=[where[n][0] for n in order], ndmin=2, dtype=float)
    except ValueError as e:
        msg = str(e).splitlines()[0]
        mm = re.search(r"row (\d+), column (\d+)", msg)
        col = cols[int(mm.group(2)) - 1] if mm and int(mm.group(2)) - 1 < len(cols) else "CSV"
        raise DataError(f"{col}: unreadable value ({msg})", p) from None
    fields = {n: (data[:, k], where[n][1]) for k, n in enumerate(order)}
    return _to_record(fields, hdr, cfg, p, str(p), lim)


# --- binary logs (.bbl / .bfl) via orangebox ---------------------------------------------
@contextlib.contextmanager
def _quiet_orangebox():
    """orangebox logs a warning per missing optional header; keep our output clean."""
    lg = logging.getLogger("orangebox")
    old = lg.level
    lg.setLevel(logging.ERROR)
    try:
        yield
    finally:
        lg.setLevel(old)


def blackbox_log_count(path) -> int:
    """Number of logs in a ``.bbl`` / ``.bfl`` file (each starts with the ``H Product:Blackbox`` line)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as e:
        raise DataError(f"cannot read blackbox log ({e.strerror})", p) from None
    if not data.startswith(LOG_START):
        raise DataError("not a blackbox log (does not start with 'H Product:Blackbox ...')", p)
    return data.count(LOG_START)


def read_betaflight_bbl(path, cfg: BetaflightConfig | None = None, index: int | None = None,
                        on_progress: Callable[[float], None] | None = None, *,
                        limits: PlausibilityLimits | None = None, spikes: str | None = None) -> list[MargRecord]:
    """Decode a binary blackbox log with ``orangebox`` into one SI / FLU record per log.

    Parameters
    ----------
    index : int, optional
        1-based log number inside the file; None reads every log with at least 10 frames
        (Betaflight writes a new log per arming, often with empty ones in between).
    on_progress : callable, optional
        Called with the fraction of the file decoded so far (0..1).
    limits, spikes : per-sample plausibility limits and spike mode (:mod:`margnet.io.limits`);
        a message's sample number counts the decoded frames of that log from 0.

    A log cut short (no ``End of log`` event, e.g. power loss) keeps the frames read
    before the truncation.
    """
    import orangebox

    p = Path(path)
    cfg = cfg or BetaflightConfig()
    lim = resolve_limits(limits, spikes)
    n_logs = blackbox_log_count(p)
    todo = [index] if index is not None else list(range(1, n_logs + 1))
    if index is not None and not 1 <= index <= n_logs:
        raise DataError(f"log index {index} out of range (the file holds {n_logs} logs)", p)
    out, skipped = [], []
    with _quiet_orangebox():
        try:
            parser = orangebox.Parser.load(str(p))
        except Exception as e:  # orangebox raises bare RuntimeError / ValueError on bad headers
            raise DataError(f"corrupt blackbox header ({type(e).__name__}: {e})", p) from None
        for k, li in enumerate(todo):
            try:
                parser.set_log_index(li)
            except Exception as e:
                raise DataError(f"log {li}: corrupt header ({type(e).__name__}: {e})", p) from None
            names = parser.field_names
            idx = {n: names.index(n) for n in _FIELDS if n in names}
            rows: list[list[float]] = []
            sel = list(idx.values())
            reader = parser.reader
            total = max(len(reader), 1)
            try:
                for j, fr in enumerate(parser.frames()):
                    d = fr.data
                    rows.append([d[i] for i in sel])
                    if on_progress is not None and j % 20000 == 0:
                        on_progress((k + reader.tell() / total) / len(todo))
            except (IndexError, TypeError, StopIteration):
                # orangebox runs off the end of a truncated log inside a frame: keep what was decoded
                pass
            except Exception as e:
                raise DataError(f"log {li}: corrupt frame data ({type(e).__name__}: {e})", p) from None
            src = f"{p}#{li}" if n_logs > 1 else str(p)
            if len(rows) < 10 and index is None:
                skipped.append(li)
                continue
            arr = np.asarray(rows, dtype=float).reshape(len(rows), len(sel))
            cols = {n: (arr[:, c], "") for c, n in enumerate(idx)}
            out.append(_to_record(cols, parser.headers, cfg, f"{p} (log {li})" if n_logs > 1 else p, src, lim))
    if on_progress is not None:
        on_progress(1.0)
    if not out:
        raise DataError(f"no log with frames (logs {skipped} hold fewer than 10 frames)", p)
    return out
