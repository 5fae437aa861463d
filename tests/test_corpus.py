"""The bad-input corpus (issue 15): every reader, command and config, given broken input, fails cleanly.

One session fixture generates the corpus under a temporary folder from tiny valid inputs (a
database, a dataset, two small models, generic CSV / HDF5 logs, Betaflight CSV and ``.bbl``
logs, a BROAD trial, a quadrotor flight folder, a trajectory file, configs and a mapping file)
and from the real sample files of ``../shared/data`` (those cases skip when it is absent):
NaN / inf, gaps and time going backwards, wrong units, a 1e30 row, missing channels and
columns, empty, truncated (half length) and corrupt files (random bytes, a pickle payload
renamed ``.safetensors``, text renamed ``.h5``), unwritable outputs with valid inputs (the
output corpus itself is :mod:`test_outputs`), configs with unknown keys, wrong types, inf / NaN /
huge numbers, a model that does not match the dataset and a mapping naming missing columns.

For every case: exit status 2; exactly one line on stderr, ``error: <the right file>: ...`` (or
naming the flag / key); no traceback and no warning anywhere in the output; nothing written to
the case's output folder, to the current directory or beside the inputs. Commands run in-process
through :func:`margnet.cli.main` (output captured at the file-descriptor level, so what C code and
child processes print is seen too, and warnings count as output); a few run in a fresh interpreter
as a user's shell would. ``test_corpus_summary`` prints the counts.
"""

from __future__ import annotations

import pickle
import re
import shlex
import shutil
import subprocess
import traceback
import warnings
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.io as sio

from _real_synth import marg_from_truth, truth
from conftest import PAPER_RESULTS, SHARED
from margnet.cli import main
from margnet.dataset import DatasetConfig, build_dataset
from margnet.io.database import write_database
from test_dataset import EARTH_UT, analytic_scenario
from test_io_betaflight import BBL_FIELDS, HEADERS, bbl_rows, encode_bbl, write_blackbox_csv
from test_outputs import MARGNET, _dir_targets, _file_targets

DATA = SHARED / "data"
HEAD = "ts,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z,mag_x,mag_y,mag_z"
TINY_SIM = """
total_duration_s = 8.0
duration_range_s = [4.0, 4.0]
min_scenarios = 2
classes = ["random", "roll"]
"""
#: a pickle that creates this file when unpickled: it must never exist
PWNED = "PWNED-by-pickle"


class _Payload:
    def __init__(self, path: str):
        self.path = path

    def __reduce__(self):
        return (open, (self.path, "w"))


# ---- the cases --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Case:
    """One bad input.

    ``argv``: the command line, with ``{c}`` the corpus folder and ``{o}`` this case's (empty)
    output folder. ``names``: what the error line names -- a path (the line then starts with
    ``error: PATH: ``, or ``error: PATH#N: `` for log N of a multi-log file) or else a flag / key /
    value the line must contain. ``says``: a fragment of the problem the message must state
    (case-insensitive). ``shared``: an input made from ``../shared/data``. ``sub``: run in a fresh
    interpreter. ``xfail``: the reason of a known failure whose fix is in someone else's code.
    """

    id: str
    argv: str
    names: str
    says: str = ""
    shared: bool = False
    sub: bool = False
    xfail: str = ""


def _c(id_, argv, names, says="", **kw) -> Case:
    return Case(id_, argv, names, says, **kw)


G = "{c}/good"
EST = f"--model {G}/mag.safetensors --out {{o}}/est --no-plot"
IMU_EST = f"--model {G}/imu.safetensors --out {{o}}/est --no-plot"
TRAIN = "--arch cfnn1 --hidden 3 --inputs AccGyr --max-epochs 2 --quiet --out {o}/m.safetensors"
SIM = f"--config {G}/sim.toml --quiet --workers 1 --out {{o}}/db.h5"
DSB = "--out {o}/ds.h5 --quiet"
SWEEP = "--workers 1 --dashboard ''"
QR = "{c}/qr/%s"
FL = "dataset from-logs {c}/qr/%s --out {o}/ds.h5 --quiet"
VF = "validate flights {c}/qr/%s --model {c}/good/imu.safetensors"

CASES: list[Case] = [
    # -- generic CSV logs (rough log, filters run --log, estimate) --
    _c("csv-nan", "rough log {c}/csv/nan.csv --out {o}/t.h5", "{c}/csv/nan.csv", "NaN", sub=True),
    _c("csv-inf", "filters run --log {c}/csv/inf.csv --out {o}/q.h5", "{c}/csv/inf.csv", "inf"),
    _c("csv-gap", "rough log {c}/csv/gap.csv --out {o}/t.h5", "{c}/csv/gap.csv", "gap"),
    _c("csv-backwards", "filters run --log {c}/csv/backwards.csv --out {o}/q.h5", "{c}/csv/backwards.csv",
       "not strictly increasing"),
    _c("csv-repeated-time", f"estimate {{c}}/csv/repeated.csv {EST}", "{c}/csv/repeated.csv",
       "not strictly increasing"),
    _c("csv-time-in-ms", "rough log {c}/csv/time_ms.csv --out {o}/t.h5", "{c}/csv/time_ms.csv", "look like ms"),
    _c("csv-gyr-deg-as-rad", f"estimate {{c}}/csv/gyr_degs.csv {EST}", "{c}/csv/gyr_degs.csv", "deg/s"),
    _c("csv-acc-g-as-mps2", "rough log {c}/csv/acc_g.csv --out {o}/t.h5", "{c}/csv/acc_g.csv",
       "g given as m/s^2"),
    _c("csv-mag-raw-counts", "filters run --log {c}/csv/mag_counts.csv --out {o}/q.h5", "{c}/csv/mag_counts.csv",
       "median |mag|"),
    _c("csv-acc-1e30", f"estimate {{c}}/csv/acc_1e30.csv {EST}", "{c}/csv/acc_1e30.csv", "outside the plausible"),
    _c("csv-row-1e30", "rough log {c}/csv/row_1e30.csv --out {o}/t.h5", "{c}/csv/row_1e30.csv",
       "outside the plausible"),
    _c("csv-gyr-1e30", "filters run --log {c}/csv/gyr_1e30.csv --out {o}/q.h5", "{c}/csv/gyr_1e30.csv",
       "outside the plausible"),
    _c("csv-missing-gyr_z", "rough log {c}/csv/no_gyr_z.csv --out {o}/t.h5", "{c}/csv/no_gyr_z.csv",
       "missing column 'gyr_z'"),
    _c("csv-no-mag-for-mag-model", f"estimate {{c}}/csv/no_mag.csv {EST}", "{c}/csv/no_mag.csv", "mag"),
    _c("csv-empty", "rough log {c}/csv/empty.csv --out {o}/t.h5", "{c}/csv/empty.csv", "empty"),
    _c("csv-header-only", "filters run --log {c}/csv/header_only.csv --out {o}/q.h5", "{c}/csv/header_only.csv",
       "samples"),
    _c("csv-one-row", f"estimate {{c}}/csv/one_row.csv {EST}", "{c}/csv/one_row.csv", "samples"),
    _c("csv-half", "rough log {c}/csv/half.csv --out {o}/t.h5", "{c}/csv/half.csv", ""),
    _c("csv-random-bytes", "filters run --log {c}/csv/random.csv --out {o}/q.h5", "{c}/csv/random.csv", ""),
    _c("csv-text-cell", "rough log {c}/csv/text_cell.csv --out {o}/t.h5", "{c}/csv/text_cell.csv",
       "unreadable value"),
    _c("csv-ragged-row", f"estimate {{c}}/csv/ragged.csv {EST}", "{c}/csv/ragged.csv", ""),
    _c("csv-only-ts-column", "rough log {c}/csv/only_ts.csv --out {o}/t.h5", "{c}/csv/only_ts.csv",
       "missing column"),
    # -- generic HDF5 logs --
    _c("h5-nan-acc", f"estimate {{c}}/h5/nan.h5 {IMU_EST}", "{c}/h5/nan.h5", "NaN"),
    _c("h5-missing-gyr", "filters run --log {c}/h5/no_gyr.h5 --out {o}/q.h5", "{c}/h5/no_gyr.h5", "gyr"),
    _c("h5-acc-2-columns", "rough log {c}/h5/acc_2col.h5 --out {o}/t.h5", "{c}/h5/acc_2col.h5", "shape"),
    _c("h5-length-mismatch", f"estimate {{c}}/h5/lengths.h5 {IMU_EST}", "{c}/h5/lengths.h5", "length"),
    _c("h5-backwards", "filters run --log {c}/h5/backwards.h5 --out {o}/q.h5", "{c}/h5/backwards.h5",
       "not strictly increasing"),
    _c("h5-gyr-deg-as-rad", "rough log {c}/h5/gyr_degs.h5 --out {o}/t.h5", "{c}/h5/gyr_degs.h5", "deg/s"),
    _c("h5-acc-1e30", f"estimate {{c}}/h5/acc_1e30.h5 {IMU_EST}", "{c}/h5/acc_1e30.h5", "outside the plausible"),
    _c("h5-text-renamed", "filters run --log {c}/h5/text.h5 --out {o}/q.h5", "{c}/h5/text.h5", "HDF5"),
    _c("h5-half", f"estimate {{c}}/h5/half.h5 {IMU_EST}", "{c}/h5/half.h5", "HDF5"),
    _c("h5-random-bytes", "rough log {c}/h5/random.h5 --out {o}/t.h5", "{c}/h5/random.h5", "HDF5"),
    _c("h5-empty-file", "filters run --log {c}/h5/empty.h5 --out {o}/q.h5", "{c}/h5/empty.h5", "HDF5"),
    _c("h5-no-datasets", "rough log {c}/h5/no_datasets.h5 --out {o}/t.h5", "{c}/h5/no_datasets.h5", "missing"),
    _c("h5-acc-strings", f"estimate {{c}}/h5/acc_strings.h5 {IMU_EST}", "{c}/h5/acc_strings.h5", "acc"),
    _c("h5-ts-scalar", "filters run --log {c}/h5/ts_scalar.h5 --out {o}/q.h5", "{c}/h5/ts_scalar.h5", ""),
    _c("h5-baro-2e5", "rough log {c}/h5/baro_2e5.h5 --out {o}/t.h5", "{c}/h5/baro_2e5.h5", "baro"),
    # -- Betaflight blackbox CSV (blackbox_decode layout + .headers.csv) --
    _c("bfcsv-nan", "rough log {c}/bf/nan.csv --out {o}/t.h5", "{c}/bf/nan.csv", ""),
    _c("bfcsv-missing-gyro", "rough log {c}/bf/no_gyro.csv --out {o}/t.h5", "{c}/bf/no_gyro.csv", "gyroADC[2]"),
    _c("bfcsv-half", "filters run --log {c}/bf/half.csv --out {o}/q.h5", "{c}/bf/half.csv", ""),
    _c("bfcsv-acc-1e9", "rough log {c}/bf/acc_1e9.csv --out {o}/t.h5", "{c}/bf/acc_1e9.csv", "accSmooth[2]"),
    _c("bfcsv-backwards", "filters run --log {c}/bf/backwards.csv --out {o}/q.h5", "{c}/bf/backwards.csv",
       "increasing"),
    _c("bfcsv-header-only", "rough log {c}/bf/header_only.csv --out {o}/t.h5", "{c}/bf/header_only.csv", ""),
    _c("bfcsv-text-cell", f"estimate {{c}}/bf/text_cell.csv {IMU_EST}", "{c}/bf/text_cell.csv", ""),
    _c("bfcsv-acc_1G-wrong", "rough log {c}/bf/acc1g.csv --out {o}/t.h5", "{c}/bf/acc1g.csv", ""),
    # -- Betaflight binary .bbl / .BFL --
    _c("bbl-random-bytes", "rough log {c}/bbl/random.bbl --out {o}/t.h5", "{c}/bbl/random.bbl", "", sub=True),
    _c("bbl-empty", "filters run --log {c}/bbl/empty.bbl --out {o}/q.h5", "{c}/bbl/empty.bbl", ""),
    _c("bbl-header-only", "rough log {c}/bbl/header_only.bbl --out {o}/t.h5", "{c}/bbl/header_only.bbl", ""),
    _c("bbl-text-renamed", f"estimate {{c}}/bbl/text.BFL {IMU_EST}", "{c}/bbl/text.BFL", ""),
    _c("bbl-gyro-1e30", "rough log {c}/bbl/gyro_spike.bbl --out {o}/t.h5", "{c}/bbl/gyro_spike.bbl",
       "outside the plausible"),
    _c("bbl-gyro_scale-deg-as-rad", "filters run --log {c}/bbl/gyro_scale.bbl --out {o}/q.h5",
       "{c}/bbl/gyro_scale.bbl", "gyro"),
    _c("bbl-acc_1G-wrong", "rough log {c}/bbl/acc1g.bbl --out {o}/t.h5", "{c}/bbl/acc1g.bbl", "acc"),
    _c("bbl-no-frames-after-header", f"estimate {{c}}/bbl/few_frames.bbl {IMU_EST}", "{c}/bbl/few_frames.bbl",
       ""),
    # a blackbox log cut short at a frame (power loss, half a file) keeps the frames before the cut by design
    # (read_betaflight_bbl, test_io_betaflight); a cut inside the header or no frame at all is bad input
    _c("bfl-real-cut-in-header", "rough log {c}/real/LOG00037_header_cut.BFL --out {o}/t.h5",
       "{c}/real/LOG00037_header_cut.BFL", "", shared=True),
    _c("bfl-real-header-only", "filters run --log {c}/real/LOG00037_header_only.BFL --out {o}/q.h5",
       "{c}/real/LOG00037_header_only.BFL", "frames", shared=True),
    _c("bfl-real-zeroed-frames", f"estimate {{c}}/real/LOG00037_zeroed.BFL {IMU_EST}", "{c}/real/LOG00037_zeroed.BFL",
       "frames", shared=True),
    # -- BROAD trials --
    _c("mat-nan-gyr", "filters run --broad {c}/mat/nan.mat --out {o}/q.h5", "{c}/mat/nan.mat", "non-finite"),
    _c("mat-missing-imu_mag", "filters run --broad {c}/mat/no_mag.mat --out {o}/q.h5", "{c}/mat/no_mag.mat",
       "imu_mag"),
    _c("mat-half", "filters run --broad {c}/mat/half.mat --out {o}/q.h5", "{c}/mat/half.mat", "", sub=True),
    _c("mat-random-bytes", "filters run --log {c}/mat/random.mat --out {o}/q.h5", "{c}/mat/random.mat", ""),
    _c("mat-text-renamed", "rough log {c}/mat/text.mat --out {o}/t.h5", "{c}/mat/text.mat", ""),
    _c("mat-empty", "filters run --broad {c}/mat/empty.mat --out {o}/q.h5", "{c}/mat/empty.mat", ""),
    _c("mat-gyr-deg-as-rad", "filters run --broad {c}/mat/gyr_degs.mat --out {o}/q.h5", "{c}/mat/gyr_degs.mat",
       "deg/s"),
    _c("mat-acc-1e30", "filters run --broad {c}/mat/acc_1e30.mat --out {o}/q.h5", "{c}/mat/acc_1e30.mat",
       "outside the plausible"),
    _c("mat-rate-zero", "filters run --broad {c}/mat/rate0.mat --out {o}/q.h5", "{c}/mat/rate0.mat", "rate"),
    _c("mat-rate-nan", "filters run --broad {c}/mat/rate_nan.mat --out {o}/q.h5", "{c}/mat/rate_nan.mat",
       "rate"),
    _c("mat-acc-2-columns", "filters run --broad {c}/mat/acc_2col.mat --out {o}/q.h5", "{c}/mat/acc_2col.mat",
       "imu_acc"),
    _c("mat-acc-g-as-mps2", "rough log {c}/mat/acc_g.mat --out {o}/t.h5", "{c}/mat/acc_g.mat", "median norm"),
    _c("broad-folder-nan-trial", f"validate broad {G}/mag.safetensors --data {{c}}/bdir/nan",
       "{c}/bdir/nan/01_nan.mat", "non-finite"),
    _c("broad-folder-half-trial", "filters broad --data {c}/bdir/half --out {o}/fb", "{c}/bdir/half/01_half.mat", ""),
    _c("broad-folder-empty", f"validate broad {G}/mag.safetensors --data {{c}}/bdir/none", "{c}/bdir/none", ""),
    _c("mat-real-half", "filters run --broad {c}/real/broad10_half.mat --out {o}/q.h5",
       "{c}/real/broad10_half.mat", "", shared=True),
    _c("mat-real-mag-raw-counts", "rough log {c}/real/broad10_mag_counts.mat --out {o}/t.h5",
       "{c}/real/broad10_mag_counts.mat", "mag", shared=True),
    # -- quadrotor flight folders path_*/IMU_1.csv + GT.csv (margnet.io.quadrotor) --
    _c("qr-missing-gt", FL % "no_gt", QR % "no_gt", "no flights"),
    _c("qr-imu-nan", FL % "imu_nan", QR % "imu_nan/IMU_1.csv", "non-finite"),
    _c("qr-imu-missing-gyr_z", VF % "imu_no_gyr_z", QR % "imu_no_gyr_z/IMU_1.csv", "Gyr_Z"),
    _c("qr-imu-gap", FL % "imu_gap", QR % "imu_gap/IMU_1.csv", "gap"),
    _c("qr-imu-acc-g", VF % "imu_acc_g", QR % "imu_acc_g/IMU_1.csv", "units"),
    _c("qr-imu-acc-1e30", FL % "imu_acc_1e30", QR % "imu_acc_1e30/IMU_1.csv", "outside the plausible"),
    _c("qr-imu-gyr-1e30", VF % "imu_gyr_1e30", QR % "imu_gyr_1e30/IMU_1.csv", "outside the plausible"),
    _c("qr-imu-half", FL % "imu_half", QR % "imu_half/IMU_1.csv", "cut short"),
    _c("qr-imu-header-only", FL % "imu_header_only", QR % "imu_header_only/IMU_1.csv", "rows"),
    _c("qr-gt-empty", VF % "gt_empty", QR % "gt_empty/GT.csv", ""),
    _c("qr-gt-random-bytes", FL % "gt_random", QR % "gt_random/GT.csv", ""),
    _c("qr-gt-backwards", FL % "gt_backwards", QR % "gt_backwards/GT.csv", "goes back"),
    _c("qr-gt-north-1e30", VF % "gt_north_1e30", QR % "gt_north_1e30/GT.csv", "North"),
    _c("qr-real-imu-half", "dataset from-logs {c}/qr/real_imu_half --out {o}/ds.h5 --quiet",
       "{c}/qr/real_imu_half/IMU_1.csv", "cut short", shared=True),
    _c("qr-real-gt-half", "validate flights {c}/qr/real_gt_half --model {c}/good/imu.safetensors",
       "{c}/qr/real_gt_half/GT.csv", "cut short", shared=True),
    _c("flights-config-unknown-key", "dataset from-logs {c}/good/flight --config {c}/cfg/flights_unknown.toml "
       "--out {o}/ds.h5 --quiet", "{c}/cfg/flights_unknown.toml", "unknown key"),
    _c("flights-model-random", "validate flights {c}/good/flight --model {c}/model/random.safetensors",
       "{c}/model/random.safetensors", "safetensors"),
    _c("flights-mapping-unknown", "dataset from-logs {c}/good/flight --mapping {c}/cfg/map_unknown.toml "
       "--out {o}/ds.h5 --quiet", "{c}/cfg/map_unknown.toml", "unknown key"),
    # -- databases --
    _c("db-half", "database stats {c}/db/half.h5", "{c}/db/half.h5", ""),
    _c("db-text-renamed", f"dataset build {{c}}/db/text.h5 {DSB}", "{c}/db/text.h5", "HDF5"),
    _c("db-random-bytes", "filters run --db {c}/db/random.h5 --out {o}/q.h5", "{c}/db/random.h5", "HDF5"),
    _c("db-empty-file", f"dataset build {{c}}/db/empty.h5 {DSB}", "{c}/db/empty.h5", "HDF5"),
    _c("db-is-a-dataset", f"dataset build {G}/ds.h5 {DSB}", f"{G}/ds.h5", "not a margnet database"),
    _c("db-empty-hdf5", "database stats {c}/db/no_attrs.h5", "{c}/db/no_attrs.h5", "not a margnet database"),
    _c("db-nan-acc", f"dataset build {{c}}/db/nan.h5 {DSB}", "{c}/db/nan.h5", "non-finite"),
    _c("db-acc-1e30", f"dataset build {{c}}/db/acc_1e30.h5 {DSB}", "{c}/db/acc_1e30.h5", "outside the plausible"),
    _c("db-missing-gyro", "database stats {c}/db/no_gyr.h5", "{c}/db/no_gyr.h5", "gyr_rads"),
    _c("db-no-scenarios", f"dataset build {{c}}/db/no_scenarios.h5 {DSB}", "{c}/db/no_scenarios.h5",
       "no scenarios"),
    _c("db-rate-nan", f"dataset build {{c}}/db/rate_nan.h5 {DSB}", "{c}/db/rate_nan.h5", "rate"),
    _c("db-acc-2-columns", f"dataset build {{c}}/db/acc_2col.h5 {DSB}", "{c}/db/acc_2col.h5", "shape"),
    _c("db-config-garbled", "database stats {c}/db/bad_header.h5", "{c}/db/bad_header.h5", ""),
    _c("db-unknown-scenario", f"filters run --db {G}/db.h5 --scenario nope --out {{o}}/q.h5", f"{G}/db.h5", "nope"),
    _c("db-reproduce-half", f"reproduce --database {{c}}/db/half.h5 --out {{o}}/rep {SWEEP}", "{c}/db/half.h5",
       ""),
    _c("db-experiment-rate-text", f"experiment rate {G}/ds.h5 --database {{c}}/db/text.h5 --out {{o}}/exp "
       f"{SWEEP}", "{c}/db/text.h5", ""),
    # -- datasets --
    _c("ds-half", "dataset info {c}/ds/half.h5", "{c}/ds/half.h5", ""),
    _c("ds-text-renamed", f"train {{c}}/ds/text.h5 {TRAIN}", "{c}/ds/text.h5", "HDF5"),
    _c("ds-random-bytes", f"predict {G}/imu.safetensors {{c}}/ds/random.h5", "{c}/ds/random.h5", "HDF5"),
    _c("ds-empty-file", f"evaluate {{c}}/ds/empty.h5 {G}/imu.safetensors", "{c}/ds/empty.h5", "HDF5"),
    _c("ds-is-a-database", f"train {G}/db.h5 {TRAIN}", f"{G}/db.h5", "not a margnet dataset"),
    _c("ds-nan-channel", f"train {{c}}/ds/nan.h5 {TRAIN}", "{c}/ds/nan.h5", "non-finite"),
    _c("ds-gyr-1e30", f"predict {G}/imu.safetensors {{c}}/ds/gyr_1e30.h5 --split all", "{c}/ds/gyr_1e30.h5",
       "Gyr"),
    _c("ds-target-1e30", f"train {{c}}/ds/target_1e30.h5 {TRAIN}", "{c}/ds/target_1e30.h5", "target"),
    _c("ds-missing-splits", "dataset info {c}/ds/no_splits.h5", "{c}/ds/no_splits.h5", "splits"),
    _c("ds-rate-zero", f"evaluate {{c}}/ds/rate0.h5 {G}/imu.safetensors", "{c}/ds/rate0.h5", "rate_hz"),
    _c("ds-empty-train-split", f"train {{c}}/ds/empty_train.h5 {TRAIN}", "{c}/ds/empty_train.h5", "train"),
    _c("ds-split-unknown-scenario", "dataset info {c}/ds/bad_split.h5", "{c}/ds/bad_split.h5", "unknown scenario"),
    _c("ds-missing-target", f"predict {G}/imu.safetensors {{c}}/ds/no_target.h5", "{c}/ds/no_target.h5",
       "target"),
    _c("ds-columns-garbled", "dataset info {c}/ds/bad_columns.h5", "{c}/ds/bad_columns.h5", "columns"),
    _c("ds-channel-rows-short", f"train {{c}}/ds/short_channel.h5 {TRAIN}", "{c}/ds/short_channel.h5", "Acc"),
    _c("ds-experiment-half", f"experiment table4 {{c}}/ds/half.h5 --out {{o}}/exp {SWEEP}", "{c}/ds/half.h5", ""),
    _c("ds-experiment-text", "experiment baselines {c}/ds/text.h5 --out {o}/exp --no-dask", "{c}/ds/text.h5", ""),
    _c("ds-reproduce-random", f"reproduce --dataset {{c}}/ds/random.h5 --out {{o}}/rep {SWEEP}",
       "{c}/ds/random.h5", ""),
    _c("export-config-unknown-key", f"export {G}/imu.safetensors --c {{o}}/c --config {{c}}/cfg/ds_unknown.toml "
       "--no-verify --no-bench --quiet", "{c}/cfg/ds_unknown.toml", "unknown key"),
    _c("export-flag-raw-rate-nan", f"export {G}/imu.safetensors --c {{o}}/c --raw-rate nan --no-verify --no-bench "
       "--quiet", "--raw-rate"),
    _c("ds-export-chain-half", f"export {G}/imu.safetensors --c {{o}}/c --dataset {{c}}/ds/half.h5 --no-verify "
       "--no-bench --quiet", "{c}/ds/half.h5", ""),
    # -- a model that does not match the dataset / log --
    _c("model-vs-dataset-channels", f"predict {G}/mag.safetensors {G}/ds_nogrd.h5", f"{G}/ds_nogrd.h5", "GRDa"),
    _c("model-vs-dataset-evaluate", f"evaluate {G}/ds_nogrd.h5 {G}/mag.safetensors", f"{G}/ds_nogrd.h5", "GRDa"),
    _c("train-inputs-vs-dataset", f"train {G}/ds_nogrd.h5 --arch cfnn1 --hidden 3 --inputs AccGyrMagGRDaIMUf "
       "--quiet --out {o}/m.safetensors", f"{G}/ds_nogrd.h5", "GRDa"),
    _c("model-columns-vs-spec", f"predict {{c}}/model/columns.safetensors {G}/ds.h5", "{c}/model/columns.safetensors",
       "column"),
    _c("model-mag-on-imu-log", f"estimate {G}/log_nomag.h5 {EST}", f"{G}/log_nomag.h5", "mag"),
    # -- model files --
    _c("model-half", "info {c}/model/half.safetensors", "{c}/model/half.safetensors", "safetensors"),
    _c("model-random-bytes", f"predict {{c}}/model/random.safetensors {G}/ds.h5", "{c}/model/random.safetensors",
       "safetensors"),
    _c("model-pickle-info", "info {c}/model/pickle.safetensors", "{c}/model/pickle.safetensors", "safetensors",
       sub=True),
    _c("model-pickle-estimate", f"estimate {G}/log.csv --model {{c}}/model/pickle.safetensors --out {{o}}/est",
       "{c}/model/pickle.safetensors", "safetensors"),
    _c("model-text-renamed", "export {c}/model/text.safetensors --onnx {o}/m.onnx", "{c}/model/text.safetensors",
       "safetensors"),
    _c("model-empty-file", f"evaluate {G}/ds.h5 {{c}}/model/empty.safetensors", "{c}/model/empty.safetensors",
       "safetensors"),
    _c("model-no-metadata", "info {c}/model/no_meta.safetensors", "{c}/model/no_meta.safetensors", "metadata"),
    _c("model-metadata-not-json", f"predict {{c}}/model/meta_json.safetensors {G}/ds.h5",
       "{c}/model/meta_json.safetensors", "JSON"),
    _c("model-tensor-shape", "export {c}/model/shape.safetensors --c {o}/c --no-verify --no-bench --quiet",
       "{c}/model/shape.safetensors", "shape"),
    _c("model-nan-weight", "info {c}/model/nan.safetensors", "{c}/model/nan.safetensors", "non-finite"),
    _c("model-is-a-dataset", f"info {G}/ds.h5", f"{G}/ds.h5", "safetensors"),
    _c("model-header-length-2e60", "info {c}/model/header_len.safetensors", "{c}/model/header_len.safetensors",
       "safetensors"),
    _c("model-args-swapped", f"predict {G}/ds.h5 {G}/imu.safetensors", f"{G}/ds.h5", "safetensors"),
    _c("model-validate-half", "validate broad {c}/model/half.safetensors --data {c}/bdir/good",
       "{c}/model/half.safetensors", "safetensors"),
    _c("model-estimate-random", f"estimate {G}/log.csv --model {{c}}/model/random.safetensors --out {{o}}/est",
       "{c}/model/random.safetensors", "safetensors"),
    _c("model-scaling-garbled", "info {c}/model/scaling.safetensors", "{c}/model/scaling.safetensors", "scaling"),
    # -- trajectory files (simulate --from) --
    _c("traj-half", f"simulate --from {{c}}/traj/half.h5 {SIM}", "{c}/traj/half.h5", ""),
    _c("traj-text-renamed", f"simulate --from {{c}}/traj/text.h5 {SIM}", "{c}/traj/text.h5", "HDF5"),
    _c("traj-is-a-database", f"simulate --from {G}/db.h5 {SIM}", f"{G}/db.h5", "not a margnet trajectory"),
    _c("traj-nan", f"simulate --from {{c}}/traj/nan.h5 {SIM}", "{c}/traj/nan.h5", "non-finite"),
    _c("traj-rate-missing", f"simulate --from {{c}}/traj/no_rate.h5 {SIM}", "{c}/traj/no_rate.h5", "rate_hz"),
    _c("traj-rate-nan", f"simulate --from {{c}}/traj/rate_nan.h5 {SIM}", "{c}/traj/rate_nan.h5", "rate_hz"),
    _c("traj-position-1e30", f"simulate --from {{c}}/traj/pos_1e30.h5 {SIM}", "{c}/traj/pos_1e30.h5", "q_d"),
    _c("traj-no-trajectories", f"simulate --from {{c}}/traj/empty_group.h5 {SIM}", "{c}/traj/empty_group.h5",
       "no trajectories"),
    _c("traj-backwards", f"simulate --from {{c}}/traj/backwards.h5 {SIM}", "{c}/traj/backwards.h5",
       "not strictly increasing"),
    _c("traj-missing-qdd", f"simulate --from {{c}}/traj/no_qdd.h5 {SIM}", "{c}/traj/no_qdd.h5", "qdd_d"),
    # -- simulate configs --
    _c("sim-unknown-key", "simulate --config {c}/cfg/sim_unknown.toml --quiet --out {o}/db.h5",
       "{c}/cfg/sim_unknown.toml", "unknown key 'total_duration'"),
    _c("sim-unknown-nested-key", "simulate --config {c}/cfg/sim_nested.toml --quiet --out {o}/db.h5",
       "{c}/cfg/sim_nested.toml", "sensors"),
    _c("sim-wrong-type", "simulate --config {c}/cfg/sim_type.toml --quiet --out {o}/db.h5", "{c}/cfg/sim_type.toml",
       "total_duration_s"),
    _c("sim-inf", "simulate --config {c}/cfg/sim_inf.toml --quiet --out {o}/db.h5", "{c}/cfg/sim_inf.toml",
       "total_duration_s", sub=True),
    _c("sim-nan", "simulate --config {c}/cfg/sim_nan.toml --quiet --out {o}/db.h5", "{c}/cfg/sim_nan.toml",
       "total_duration_s"),
    _c("sim-huge", "simulate --config {c}/cfg/sim_huge.toml --quiet --out {o}/db.h5", "{c}/cfg/sim_huge.toml",
       "total_duration_s"),
    _c("sim-negative", "simulate --config {c}/cfg/sim_negative.toml --quiet --out {o}/db.h5",
       "{c}/cfg/sim_negative.toml", "total_duration_s"),
    _c("sim-json-nan", "simulate --config {c}/cfg/sim_nan.json --quiet --out {o}/db.h5", "{c}/cfg/sim_nan.json",
       "min_scenarios"),
    _c("sim-bad-toml", "simulate --config {c}/cfg/sim_syntax.toml --quiet --out {o}/db.h5",
       "{c}/cfg/sim_syntax.toml", "TOML"),
    _c("sim-unknown-class", "simulate --config {c}/cfg/sim_class.toml --quiet --out {o}/db.h5",
       "{c}/cfg/sim_class.toml", "warp"),
    _c("sim-range-one-item", "simulate --config {c}/cfg/sim_range.toml --quiet --out {o}/db.h5",
       "{c}/cfg/sim_range.toml", "duration_range_s"),
    _c("sim-int-beyond-64-bits", "simulate --config {c}/cfg/sim_bigint.toml --quiet --out {o}/db.h5",
       "{c}/cfg/sim_bigint.toml", "min_scenarios"),
    _c("sim-rate-1e9", "simulate --config {c}/cfg/sim_rate.toml --quiet --out {o}/db.h5", "{c}/cfg/sim_rate.toml",
       "rate_hz"),
    _c("sim-impossible-plan", "simulate --config {c}/cfg/sim_plan.toml --quiet --out {o}/db.h5",
       "{c}/cfg/sim_plan.toml", "min_scenarios"),
    _c("sim-json-top-level-list", "simulate --config {c}/cfg/sim_list.json --quiet --out {o}/db.h5",
       "{c}/cfg/sim_list.json", "table"),
    _c("sim-sensor-noise-inf", "simulate --config {c}/cfg/sim_noise.toml --quiet --out {o}/db.h5",
       "{c}/cfg/sim_noise.toml", "sensors.acc_noise_ug_rthz"),
    _c("sim-flag-unknown-class", "simulate --classes warp --quiet --out {o}/db.h5", "warp", ""),
    _c("sim-flag-workers-0", f"simulate --workers 0 --config {G}/sim.toml --quiet --out {{o}}/db.h5", "--workers"),
    _c("sim-config-missing", "simulate --config {c}/cfg/none.toml --quiet --out {o}/db.h5", "{c}/cfg/none.toml", ""),
    # -- dataset build configs and flags --
    _c("dscfg-unknown-key", f"dataset build {G}/db.h5 --config {{c}}/cfg/ds_unknown.toml {DSB}",
       "{c}/cfg/ds_unknown.toml", "unknown key"),
    _c("dscfg-rate-inf", f"dataset build {G}/db.h5 --config {{c}}/cfg/ds_inf.toml {DSB}", "{c}/cfg/ds_inf.toml",
       "rate_hz"),
    _c("dscfg-rate-7", f"dataset build {G}/db.h5 --config {{c}}/cfg/ds_rate7.toml {DSB}", "{c}/cfg/ds_rate7.toml",
       "6.99301"),
    _c("dscfg-antialias", f"dataset build {G}/db.h5 --config {{c}}/cfg/ds_antialias.toml {DSB}",
       "{c}/cfg/ds_antialias.toml", "antialias"),
    _c("dscfg-filter-name", f"dataset build {G}/db.h5 --config {{c}}/cfg/ds_filter.toml {DSB}",
       "{c}/cfg/ds_filter.toml", "XYZ"),
    _c("dscfg-decimation-0", f"dataset build {G}/db.h5 --config {{c}}/cfg/ds_dec0.toml {DSB}",
       "{c}/cfg/ds_dec0.toml", "decimation"),
    _c("dscfg-wrong-type", f"dataset build {G}/db.h5 --config {{c}}/cfg/ds_type.json {DSB}", "{c}/cfg/ds_type.json",
       "rate_hz"),
    _c("ds-flag-rate-nan", f"dataset build {G}/db.h5 --rate nan {DSB}", "--rate"),
    _c("ds-flag-rate-negative", f"dataset build {G}/db.h5 --rate -100 {DSB}", "--rate"),
    _c("ds-flag-rate-7", f"dataset build {G}/db.h5 --rate 7 {DSB}", "--rate", "6.99301"),
    _c("ds-flag-decimation-0", f"dataset build {G}/db.h5 --decimation 0 {DSB}", "--decimation"),
    _c("ds-flag-filters", f"dataset build {G}/db.h5 --filters FOO {DSB}", "--filters", "FOO"),
    # -- train configs and flags --
    _c("traincfg-unknown-key", f"train {G}/ds.h5 --config {{c}}/cfg/train_unknown.toml {TRAIN}",
       "{c}/cfg/train_unknown.toml", "epoch"),
    _c("traincfg-lr-nan", f"train {G}/ds.h5 --config {{c}}/cfg/train_nan.toml {TRAIN}", "{c}/cfg/train_nan.toml",
       "lr"),
    _c("traincfg-epochs-negative", f"train {G}/ds.h5 --config {{c}}/cfg/train_epochs.toml {TRAIN}",
       "{c}/cfg/train_epochs.toml", "epochs"),
    _c("traincfg-hybrid-unknown", f"train {G}/ds.h5 --config {{c}}/cfg/hybrid_unknown.toml --quiet "
       "--out {o}/m.safetensors", "{c}/cfg/hybrid_unknown.toml", "unknown key"),
    _c("traincfg-hybrid-inf", f"train {G}/ds.h5 --config {{c}}/cfg/hybrid_inf.toml --quiet --out {{o}}/m.safetensors",
       "{c}/cfg/hybrid_inf.toml", "finite"),
    _c("train-flag-max-time-nan", f"train {G}/ds.h5 --max-time nan {TRAIN}", "--max-time"),
    _c("train-flag-max-time-negative", f"train {G}/ds.h5 --max-time -5 {TRAIN}", "--max-time"),
    _c("train-flag-hidden-0", f"train {G}/ds.h5 --arch cfnn1 --hidden 0 --inputs AccGyr --quiet "
       "--out {o}/m.safetensors", "hidden"),
    _c("train-flag-inputs-bad", f"train {G}/ds.h5 --arch cfnn1 --hidden 3 --inputs AccFoo --quiet "
       "--out {o}/m.safetensors", "AccFoo"),
    _c("channels-bad-spec", "channels AccFooGyr", "AccFooGyr"),
    _c("channels-empty-spec", "channels ''", "spec"),
    # -- reproduce / experiment configs and flags --
    _c("repcfg-unknown-table", f"reproduce --config {{c}}/cfg/rep_unknown.toml --out {{o}}/rep {SWEEP}",
       "{c}/cfg/rep_unknown.toml", "unknown"),
    _c("repcfg-sim-inf", f"reproduce --config {{c}}/cfg/rep_sim_inf.toml --out {{o}}/rep {SWEEP}",
       "{c}/cfg/rep_sim_inf.toml", "total_duration_s"),
    _c("repcfg-dataset-rate-7", f"reproduce --config {{c}}/cfg/rep_rate7.toml --out {{o}}/rep {SWEEP}",
       "{c}/cfg/rep_rate7.toml", "6.99301"),
    _c("repcfg-experiment-unknown", f"reproduce --config {{c}}/cfg/rep_exp.toml --out {{o}}/rep {SWEEP}",
       "{c}/cfg/rep_exp.toml", "unknown key"),
    _c("repcfg-trainer-key", f"reproduce --config {{c}}/cfg/rep_trainer.toml --out {{o}}/rep {SWEEP}",
       "{c}/cfg/rep_trainer.toml", "epoch"),
    _c("repcfg-bad-json", f"reproduce --config {{c}}/cfg/rep_syntax.json --out {{o}}/rep {SWEEP}",
       "{c}/cfg/rep_syntax.json", "JSON"),
    _c("rep-flag-experiments", f"reproduce --experiments table4,nope --out {{o}}/rep {SWEEP}", "--experiments",
       "nope"),
    _c("exp-flag-trainer-key", f"experiment table4 {G}/ds.h5 --trainer-config '{{\"epoch\": 5}}' --out {{o}}/exp "
       f"{SWEEP}", "--trainer-config", "epoch"),
    _c("exp-flag-trainer-json", f"experiment table4 {G}/ds.h5 --trainer-config 'not json' --out {{o}}/exp {SWEEP}",
       "--trainer-config", "JSON"),
    _c("expcfg-unknown-key", f"experiment table4 {G}/ds.h5 --config {{c}}/cfg/exp_unknown.toml --out {{o}}/exp "
       f"{SWEEP}", "{c}/cfg/exp_unknown.toml", "unknown key"),
    _c("expcfg-repeats-inf", f"experiment table4 {G}/ds.h5 --config {{c}}/cfg/exp_inf.json --out {{o}}/exp {SWEEP}",
       "{c}/cfg/exp_inf.json", "repeats"),
    _c("exp-rate-without-database", f"experiment rate {G}/ds.h5 --out {{o}}/exp {SWEEP}", "--database"),
    # -- mapping files and other command configs --
    _c("map-unknown-key", f"rough log {G}/log.csv --mapping {{c}}/cfg/map_unknown.toml --out {{o}}/t.h5",
       "{c}/cfg/map_unknown.toml", "unknown key"),
    _c("map-missing-columns", f"rough log {G}/log.csv --mapping {{c}}/cfg/map_columns.toml --out {{o}}/t.h5",
       f"{G}/log.csv", "'ax'"),
    _c("map-missing-columns-estimate", f"estimate {G}/log.csv --mapping {{c}}/cfg/map_columns.toml {EST}",
       f"{G}/log.csv", "'ax'"),
    _c("map-columns-wrong-type", f"rough log {G}/log.csv --mapping {{c}}/cfg/map_type.toml --out {{o}}/t.h5",
       "{c}/cfg/map_type.toml", "columns"),
    _c("map-unknown-unit", f"rough log {G}/log.csv --mapping {{c}}/cfg/map_unit.toml --out {{o}}/t.h5",
       "{c}/cfg/map_unit.toml", "furlong"),
    _c("map-limits-nan", f"estimate {G}/log.csv --mapping {{c}}/cfg/map_limits.toml {EST}",
       "{c}/cfg/map_limits.toml", "acc_mps2"),
    _c("map-bad-toml", f"rough log {G}/log.csv --mapping {{c}}/cfg/map_syntax.toml --out {{o}}/t.h5",
       "{c}/cfg/map_syntax.toml", "TOML"),
    _c("map-axes-mirror", f"rough log {G}/log.csv --mapping {{c}}/cfg/map_axes.toml --out {{o}}/t.h5",
       "{c}/cfg/map_axes.toml", "axes"),
    _c("estcfg-unknown-key", f"estimate {G}/log.csv --config {{c}}/cfg/est_unknown.toml {EST}",
       "{c}/cfg/est_unknown.toml", "unknown key"),
    _c("est-flag-p0-two", f"estimate {G}/log.csv --p0 1,2 {EST}", "--p0"),
    _c("est-flag-v0-nan", f"estimate {G}/log.csv --v0 nan,0,0 {EST}", "--v0", "finite"),
    _c("est-flag-index", f"estimate {G}/log.csv --index 5 {EST}", f"{G}/log.csv", "index"),
    _c("est-init-nan", f"estimate {G}/log.csv --init {{c}}/cfg/init_nan.csv {EST}", "{c}/cfg/init_nan.csv", ""),
    _c("est-init-columns", f"estimate {G}/log.csv --init {{c}}/cfg/init_columns.csv {EST}",
       "{c}/cfg/init_columns.csv", ""),
    _c("roughcfg-unknown-key", f"rough log {G}/log.csv --config {{c}}/cfg/rough_unknown.toml --out {{o}}/t.h5",
       "{c}/cfg/rough_unknown.toml", "unknown key"),
    _c("filtercfg-gain-inf", f"filters run --log {G}/log.csv --config {{c}}/cfg/filter_inf.toml --out {{o}}/q.h5",
       "{c}/cfg/filter_inf.toml", "finite"),
    _c("filtercfg-unknown-key", f"filters run --log {G}/log.csv --config {{c}}/cfg/filter_unknown.toml "
       "--out {o}/q.h5", "{c}/cfg/filter_unknown.toml", "unknown key"),
    _c("filters-flag-filter", f"filters run --log {G}/log.csv --filter FOO --out {{o}}/q.h5", "FOO"),
    _c("validatecfg-unknown-key", f"validate broad {G}/mag.safetensors --data {{c}}/bdir/good "
       "--config {c}/cfg/validate_unknown.toml", "{c}/cfg/validate_unknown.toml", "unknown key"),
    _c("evaluate-flag-windows-0", f"evaluate {G}/ds.h5 {G}/imu.safetensors --windows 0", "--windows"),
    # -- unwritable outputs with valid inputs (test_outputs has every command with missing inputs) --
    _c("out-dataset-build-file-as-parent", f"dataset build {G}/db.h5 --out {{c}}/unw/f/afile/ds.h5 --quiet",
       "{c}/unw/f/afile/ds.h5", "is a file, not a directory"),
    _c("out-train-proc", f"train {G}/ds.h5 --arch cfnn1 --hidden 3 --inputs AccGyr --quiet "
       "--out /proc/margnet-test/m.safetensors", "/proc/margnet-test/m.safetensors", "/proc"),
    _c("out-predict-dir-in-place", f"predict {G}/imu.safetensors {G}/ds.h5 --out {{c}}/unw/f/adir",
       "{c}/unw/f/adir", "is a directory"),
    _c("out-estimate-file-in-place", f"estimate {G}/log.csv --model {G}/mag.safetensors --out {{c}}/unw/d/afile",
       "{c}/unw/d/afile", "is a file"),
    _c("out-rough-dev-null", f"rough log {G}/log.csv --out /dev/null", "/dev/null", "not a regular file"),
    _c("out-export-c-file-as-parent", f"export {G}/imu.safetensors --c {{c}}/unw/d/afile/sub --no-verify",
       "{c}/unw/d/afile/sub", "is a file"),
    _c("out-filters-json-grandparent", f"filters run --log {G}/log.csv --out {{o}}/q.h5 "
       "--json {c}/unw/f/afile/sub/q.json", "{c}/unw/f/afile/sub/q.json", "is a file"),
    _c("out-dataset-info-json-proc", f"dataset info {G}/ds.h5 --json /proc/ds.json", "/proc/ds.json", "/proc"),
]


# ---- the corpus -------------------------------------------------------------------------------------


def _write_csv(path: Path, rec, acc=None, gyr=None, mag=None, t=None, head: str = HEAD, mag_cols: bool = True):
    a = rec.acc_mps2 if acc is None else acc
    g = rec.gyr_rads if gyr is None else gyr
    m = rec.mag_uT if mag is None else mag
    tt = rec.t_s if t is None else t
    cols = [tt, a, g] + ([m] if mag_cols else [])
    if not mag_cols:
        head = ",".join(head.split(",")[:7])
    np.savetxt(path, np.column_stack(cols), delimiter=",", header=head, comments="", fmt="%.10g")
    return path


def _edit_line(src: Path, dst: Path, line: int, col: int, value: str) -> Path:
    lines = src.read_text().splitlines()
    cells = lines[line].split(",")
    cells[col] = value
    lines[line] = ",".join(cells)
    dst.write_text("\n".join(lines) + "\n")
    return dst


def _half(src: Path, dst: Path) -> Path:
    data = src.read_bytes()
    dst.write_bytes(data[: len(data) // 2])
    return dst


def _random(dst: Path, n: int = 4096, seed: int = 0) -> Path:
    dst.write_bytes(np.random.default_rng(seed).bytes(n))
    return dst


def _h5_copy(src: Path, dst: Path, edit) -> Path:
    shutil.copy(src, dst)
    with h5py.File(dst, "a") as f:
        edit(f)
    return dst


def _h5_log(path: Path, rec, **over) -> Path:
    d = {"ts": rec.t_s, "acc": rec.acc_mps2, "gyr": rec.gyr_rads, "mag": rec.mag_uT}
    d.update(over)
    with h5py.File(path, "w") as f:
        for k, v in d.items():
            if v is not None:
                f[k] = v
    return path


def _set(f, key, fn):
    a = f[key][()]
    del f[key]
    f[key] = fn(a)


def _replace(a, idx, value):
    a = np.array(a, dtype=float)
    a[idx] = value
    return a


def _logs(root: Path, marg):
    """Generic CSV and HDF5 logs: 20 s at 200 Hz of known motion with a magnetometer."""
    c = root / "csv"
    c.mkdir()
    good = _write_csv(root / "good" / "log.csv", marg)
    lines = good.read_text().splitlines()
    _edit_line(good, c / "nan.csv", 300, 2, "nan")
    _edit_line(good, c / "inf.csv", 300, 5, "inf")
    (c / "gap.csv").write_text("\n".join(lines[:1000] + lines[1200:]) + "\n")
    (c / "backwards.csv").write_text("\n".join(lines[:500] + [lines[501], lines[500]] + lines[502:]) + "\n")
    (c / "repeated.csv").write_text("\n".join(lines[:500] + [lines[500]] + lines[500:]) + "\n")
    _write_csv(c / "time_ms.csv", marg, t=marg.t_s * 1e3)
    _write_csv(c / "gyr_degs.csv", marg, gyr=np.rad2deg(marg.gyr_rads))
    _write_csv(c / "acc_g.csv", marg, acc=marg.acc_mps2 / 9.80665)
    _write_csv(c / "mag_counts.csv", marg, mag=marg.mag_uT * 10.9)  # HMC5883L counts (1090 LSB/gauss)
    acc = marg.acc_mps2.copy()
    acc[1234:1244, 0] = 1e30  # the case: ten rows of 1e30 m/s^2
    _write_csv(c / "acc_1e30.csv", marg, acc=acc)
    cells = lines[700].split(",")
    (c / "row_1e30.csv").write_text("\n".join(lines[:700] + [",".join([cells[0]] + ["1e30"] * 9)] + lines[701:])
                                    + "\n")
    gyr = marg.gyr_rads.copy()
    gyr[777, 2] = -1e30
    _write_csv(c / "gyr_1e30.csv", marg, gyr=gyr)
    (c / "no_gyr_z.csv").write_text("\n".join(",".join(x.split(",")[:6] + x.split(",")[7:]) for x in lines) + "\n")
    _write_csv(c / "no_mag.csv", marg, mag_cols=False)
    (c / "empty.csv").write_bytes(b"")
    (c / "header_only.csv").write_text(lines[0] + "\n")
    (c / "one_row.csv").write_text("\n".join(lines[:2]) + "\n")
    _half(good, c / "half.csv")
    _random(c / "random.csv")
    _edit_line(good, c / "text_cell.csv", 400, 4, "abc")
    (c / "ragged.csv").write_text("\n".join(lines[:600] + [",".join(lines[600].split(",")[:5])] + lines[601:]) + "\n")
    (c / "only_ts.csv").write_text("\n".join(x.split(",")[0] for x in lines) + "\n")

    h = root / "h5"
    h.mkdir()
    _h5_log(root / "good" / "log.h5", marg)
    _h5_log(root / "good" / "log_nomag.h5", marg, mag=None)
    _h5_log(h / "nan.h5", marg, acc=_replace(marg.acc_mps2, (900, 1), np.nan))
    _h5_log(h / "no_gyr.h5", marg, gyr=None)
    _h5_log(h / "acc_2col.h5", marg, acc=marg.acc_mps2[:, :2])
    _h5_log(h / "lengths.h5", marg, ts=marg.t_s[:-10])
    _h5_log(h / "backwards.h5", marg, ts=_replace(marg.t_s, 2000, marg.t_s[1500]))
    _h5_log(h / "gyr_degs.h5", marg, gyr=np.rad2deg(marg.gyr_rads))
    _h5_log(h / "acc_1e30.h5", marg, acc=_replace(marg.acc_mps2, (slice(100, 110), 2), 1e30))
    (h / "text.h5").write_text("ts,acc,gyr\n0,1,2\n")
    _half(root / "good" / "log.h5", h / "half.h5")
    _random(h / "random.h5", seed=1)
    (h / "empty.h5").write_bytes(b"")
    with h5py.File(h / "no_datasets.h5", "w"):
        pass
    _h5_log(h / "acc_strings.h5", marg, acc=np.array([["a", "b", "c"]] * marg.n, dtype="S1"))
    _h5_log(h / "ts_scalar.h5", marg, ts=np.float64(0.0))
    _h5_log(h / "baro_2e5.h5", marg, baro=_replace(np.linspace(0, 3, marg.n), 99, 2e5))


def _betaflight(root: Path, fast):
    """Blackbox CSV (+ headers) and .bbl logs: 4 s at 1 kHz."""
    b = root / "bf"
    b.mkdir()
    good = write_blackbox_csv(b / "good.csv", fast)
    lines = good.read_text().splitlines()
    head = lines[0].split(", ")

    def copy(name, text):
        (b / name).write_text(text)
        shutil.copy(b / "good.headers.csv", b / (Path(name).stem + ".headers.csv"))

    def cell(name, row, col, value):
        cells = lines[row].split(", ")
        cells[head.index(col)] = value
        copy(name, "\n".join(lines[:row] + [", ".join(cells)] + lines[row + 1:]) + "\n")

    cell("nan.csv", 900, "gyroADC[0]", "nan")
    cell("acc_1e9.csv", 801, "accSmooth[2]", "1000000000")
    cell("text_cell.csv", 1200, "gyroADC[1]", "abc")
    k = head.index("gyroADC[2]")
    copy("no_gyro.csv", "\n".join(", ".join(x.split(", ")[:k] + x.split(", ")[k + 1:]) for x in lines) + "\n")
    _half(good, b / "half.csv")
    shutil.copy(b / "good.headers.csv", b / "half.headers.csv")
    copy("backwards.csv", "\n".join(lines[:1500] + lines[1000:1200] + lines[1500:]) + "\n")
    copy("header_only.csv", lines[0] + "\n")
    (b / "acc1g.csv").write_text(good.read_text())
    (b / "acc1g.headers.csv").write_text((b / "good.headers.csv").read_text().replace("acc_1G,2048", "acc_1G,1"))

    bb = root / "bbl"
    bb.mkdir()
    rows = bbl_rows(fast)
    (root / "good" / "bf.bbl").write_bytes(encode_bbl(BBL_FIELDS, rows, HEADERS))
    _random(bb / "random.bbl", seed=2)
    (bb / "empty.bbl").write_bytes(b"")
    hdr = encode_bbl(BBL_FIELDS, rows[:1], HEADERS, end=False)
    (bb / "header_only.bbl").write_bytes(hdr[: hdr.rindex(b"\n") + 1])
    (bb / "few_frames.bbl").write_bytes(encode_bbl(BBL_FIELDS, rows[:3], HEADERS))
    (bb / "text.BFL").write_text("H Product:Blackbox flight data recorder by Nicholas Sherlock\nnot a log\n")
    g1 = BBL_FIELDS.index("gyroADC[1]")
    spiked = [r if i != 1500 else (*r[:g1], 2_000_000_000, *r[g1 + 1:]) for i, r in enumerate(rows)]
    (bb / "gyro_spike.bbl").write_bytes(encode_bbl(BBL_FIELDS, spiked, HEADERS))
    (bb / "gyro_scale.bbl").write_bytes(encode_bbl(BBL_FIELDS, rows, {**HEADERS, "gyro_scale": "0x42652ee1"}))
    (bb / "acc1g.bbl").write_bytes(encode_bbl(BBL_FIELDS, rows, {**HEADERS, "acc_1G": "1"}))


def _broad_dict(tr, marg) -> dict:
    return {"imu_gyr": marg.gyr_rads, "imu_acc": marg.acc_mps2, "imu_mag": marg.mag_uT, "opt_quat": tr["quat_wxyz"],
            "opt_pos": tr["pos_m"], "movement": (marg.t_s > 2.0).astype(np.uint8), "sampling_rate": marg.rate_hz}


def _broad(root: Path):
    """BROAD trials (.mat): 20 s of known motion at BROAD's 285.7 Hz."""
    tr = truth(duration_s=20.0, rate_hz=2000.0 / 7.0, seed=5)
    d = _broad_dict(tr, marg_from_truth(tr))
    m = root / "mat"
    m.mkdir()
    good = root / "good" / "broad.mat"
    sio.savemat(good, d)

    def bad(name, **over):
        dd = {k: v for k, v in {**d, **over}.items() if v is not None}
        sio.savemat(m / name, dd)

    bad("nan.mat", imu_gyr=_replace(d["imu_gyr"], (2000, 1), np.nan))
    bad("no_mag.mat", imu_mag=None)
    bad("gyr_degs.mat", imu_gyr=np.rad2deg(d["imu_gyr"]))
    bad("acc_1e30.mat", imu_acc=_replace(d["imu_acc"], (3000, 0), 1e30))
    bad("rate0.mat", sampling_rate=0.0)
    bad("rate_nan.mat", sampling_rate=np.nan)
    bad("acc_2col.mat", imu_acc=d["imu_acc"][:, :2])
    bad("acc_g.mat", imu_acc=d["imu_acc"] / 9.80665)
    _half(good, m / "half.mat")
    _random(m / "random.mat", seed=3)
    (m / "text.mat").write_text("imu_gyr = [1 2 3]\n")
    (m / "empty.mat").write_bytes(b"")
    for name, src in (("good", good), ("nan", m / "nan.mat"), ("half", m / "half.mat")):
        (root / "bdir" / name).mkdir(parents=True)
        shutil.copy(src, root / "bdir" / name / f"01_{name}.mat")
    (root / "bdir" / "none").mkdir()
    (root / "bdir" / "none" / "notes.txt").write_text("no trials here\n")


def _flight_csvs(tr) -> tuple[str, str]:
    """IMU_1.csv (~120 Hz) and GT.csv (10 Hz) texts of a known motion, in the quadrotor layout."""
    from margnet.core.frames import G_WORLD_MPS2, quat_rotate_inv

    t, q = tr["t_s"], tr["quat_wxyz"]
    sf = quat_rotate_inv(q, tr["acc_mps2"] - G_WORLD_MPS2)
    eul = np.rad2deg(tr["euler_rad"])
    imu = np.column_stack([t, eul, sf, np.rad2deg(tr["gyr_rads"])])
    head = "time,Euler_X,Euler_Y,Euler_Z,Acc_X,Acc_Y,Acc_Z,Gyr_X,Gyr_Y,Gyr_Z"
    imu_txt = head + "\n" + "\n".join(",".join(f"{v:.8g}" for v in row) for row in imu) + "\n"
    k = np.arange(0, t.size, 12)
    pos = tr["pos_m"][k]
    gt = np.column_stack([t[k], pos[:, 1], pos[:, 0], -pos[:, 2], pos[:, 2], eul[k, 0], -eul[k, 1],
                          90.0 - eul[k, 2], np.zeros(k.size), np.zeros(k.size)])
    gt_head = ("time,North,East,Down,height_above_takeoff(meters),roll(degrees),pitch(degrees),"
               "compass_heading(degrees),speed(m/s),distance(meters)")
    gt_txt = gt_head + "\n" + "\n".join(",".join(f"{v:.8g}" for v in row) for row in gt) + "\n"
    return imu_txt, gt_txt


def _quadrotor(root: Path):
    q = root / "qr"
    tr = truth(duration_s=30.0, rate_hz=120.0, seed=9)
    imu, gt = _flight_csvs(tr)
    good = root / "good" / "flight" / "path_01"
    good.mkdir(parents=True)
    (good / "IMU_1.csv").write_text(imu)
    (good / "GT.csv").write_text(gt)
    il, gl = imu.splitlines(), gt.splitlines()

    def flight(name, imu_text: str | bytes | None = imu, gt_text: str | bytes | None = gt):
        d = q / name
        d.mkdir(parents=True)
        for fname, content in (("IMU_1.csv", imu_text), ("GT.csv", gt_text)):
            if content is not None:
                (d / fname).write_bytes(content.encode() if isinstance(content, str) else content)

    def cell(lines, row, col, value):
        cells = lines[row].split(",")
        cells[col] = value
        return "\n".join(lines[:row] + [",".join(cells)] + lines[row + 1:]) + "\n"

    flight("no_gt", gt_text=None)
    flight("imu_nan", imu_text=cell(il, 500, 5, "nan"))
    flight("imu_no_gyr_z", imu_text="\n".join(",".join(x.split(",")[:9]) for x in il) + "\n")
    flight("imu_gap", imu_text="\n".join(il[:1000] + il[1020:]) + "\n")
    acc_g = [il[0]] + [",".join(c if not 4 <= i <= 6 else f"{float(c) / 9.80665:.8g}"
                                for i, c in enumerate(x.split(","))) for x in il[1:]]
    flight("imu_acc_g", imu_text="\n".join(acc_g) + "\n")
    flight("imu_acc_1e30", imu_text=cell(il, 800, 4, "1e30"))
    flight("imu_gyr_1e30", imu_text=cell(il, 800, 8, "1e30"))
    flight("imu_half", imu_text=imu[: len(imu) // 2])
    flight("imu_header_only", imu_text=il[0] + "\n")
    flight("gt_empty", gt_text=b"")
    flight("gt_random", gt_text=np.random.default_rng(4).bytes(4096))
    flight("gt_backwards", gt_text="\n".join(gl[:150] + gl[100:120] + gl[150:]) + "\n")
    flight("gt_north_1e30", gt_text=cell(gl, 100, 1, "1e30"))
    src = DATA / "quadrotor" / "horizontal" / "path_01"
    if src.is_dir():
        for name, cut in (("real_imu_half", "IMU_1.csv"), ("real_gt_half", "GT.csv")):
            d = q / name
            d.mkdir(parents=True)
            for f in ("IMU_1.csv", "GT.csv"):
                (_half if f == cut else shutil.copy)(src / f, d / f)


def _database_and_models(root: Path):
    g = root / "good"
    rng = np.random.default_rng(3)
    scns = [analytic_scenario(f"{i:03d}_test", s, rng) for i, s in enumerate([4.0, 3.0, 3.0, 2.5, 3.5])]
    db = g / "db.h5"
    write_database(db, scns, config={"test": True}, seed=1, earth_field_uT=EARTH_UT)
    build_dataset(db, g / "ds.h5", DatasetConfig(filters=["GRD"]), seed=0)
    build_dataset(db, g / "ds_nogrd.h5", DatasetConfig(filters=[]), seed=0)
    for key, spec in (("mag", "AccGyrMagGRDaIMUf"), ("imu", "AccGyrIMUf")):
        assert main(["train", str(g / "ds.h5"), "--arch", "cfnn1", "--hidden", "3", "--inputs", spec,
                     "--max-epochs", "2", "--quiet", "--out", str(g / f"{key}.safetensors")]) == 0

    d = root / "db"
    d.mkdir()
    s0 = "scenarios/000_test"
    _half(db, d / "half.h5")
    (d / "text.h5").write_text("scenarios: 5\n")
    _random(d / "random.h5", seed=5)
    (d / "empty.h5").write_bytes(b"")
    with h5py.File(d / "no_attrs.h5", "w") as f:
        f.create_group("scenarios")
    _h5_copy(db, d / "nan.h5", lambda f: _set(f, f"{s0}/sensors/acc_mps2", lambda a: _replace(a, (100, 0), np.nan)))
    _h5_copy(db, d / "acc_1e30.h5",
             lambda f: _set(f, f"{s0}/sensors/acc_mps2", lambda a: _replace(a, (slice(100, 110), 0), 1e30)))
    _h5_copy(db, d / "no_gyr.h5", lambda f: f.__delitem__(f"{s0}/sensors/gyr_rads"))

    def no_scenarios(f):
        for k in list(f["scenarios"]):
            del f["scenarios"][k]

    _h5_copy(db, d / "no_scenarios.h5", no_scenarios)
    _h5_copy(db, d / "rate_nan.h5", lambda f: f.attrs.__setitem__("rate_hz", np.nan))
    _h5_copy(db, d / "acc_2col.h5", lambda f: _set(f, f"{s0}/sensors/acc_mps2", lambda a: a[:, :2]))
    _h5_copy(db, d / "bad_header.h5", lambda f: f.attrs.__setitem__("config", "{not json"))

    ds = g / "ds.h5"
    e = root / "ds"
    e.mkdir()
    _half(ds, e / "half.h5")
    (e / "text.h5").write_text("a dataset\n")
    _random(e / "random.h5", seed=6)
    (e / "empty.h5").write_bytes(b"")
    train0 = "scenarios/000_test"  # in the train split (seed 0)
    _h5_copy(ds, e / "nan.h5", lambda f: _set(f, f"{train0}/Acc", lambda a: _replace(a, (50, 1), np.nan)))
    _h5_copy(ds, e / "gyr_1e30.h5", lambda f: _set(f, f"{train0}/Gyr", lambda a: _replace(a, (50, 1), 1e30)))
    _h5_copy(ds, e / "target_1e30.h5", lambda f: _set(f, f"{train0}/target", lambda a: _replace(a, (50, 1), 1e30)))
    _h5_copy(ds, e / "no_splits.h5", lambda f: f.__delitem__("splits"))
    _h5_copy(ds, e / "rate0.h5", lambda f: f.attrs.__setitem__("rate_hz", 0.0))

    def empty_train(f):
        names = [x for k in ("train", "validation", "test") for x in f["splits"][k][()]]
        del f["splits/train"], f["splits/test"]
        f["splits/train"] = np.array([], dtype=h5py.string_dtype())
        f["splits/test"] = np.array([x for x in names if x not in f["splits/validation"][()]], dtype=object).astype(
            h5py.string_dtype())

    _h5_copy(ds, e / "empty_train.h5", empty_train)

    def bad_split(f):
        v = list(f["splits/validation"][()]) + [b"999_ghost"]
        del f["splits/validation"]
        f["splits/validation"] = np.array(v, dtype=object).astype(h5py.string_dtype())

    _h5_copy(ds, e / "bad_split.h5", bad_split)
    _h5_copy(ds, e / "no_target.h5", lambda f: f.__delitem__("scenarios/001_test/target"))
    _h5_copy(ds, e / "bad_columns.h5", lambda f: f.attrs.__setitem__("columns", "{not json"))
    _h5_copy(ds, e / "short_channel.h5", lambda f: _set(f, f"{train0}/Acc", lambda a: a[:-7]))

    from safetensors.numpy import save_file

    from margnet.nn.modelfile import read_model_file, write_model_file

    model = g / "imu.safetensors"
    m = root / "model"
    m.mkdir()
    _half(model, m / "half.safetensors")
    _random(m / "random.safetensors", seed=7)
    (m / "pickle.safetensors").write_bytes(pickle.dumps(_Payload(str(root / PWNED))))
    (m / "text.safetensors").write_text("weights: none\n")
    (m / "empty.safetensors").write_bytes(b"")
    tensors, meta = read_model_file(model)
    save_file(dict(tensors), str(m / "no_meta.safetensors"))
    save_file(dict(tensors), str(m / "meta_json.safetensors"), metadata={"margnet": "{not json"})
    t2 = dict(tensors)
    t2["IW1"] = t2["IW1"][:, :-1].copy()
    write_model_file(m / "shape.safetensors", t2, meta)
    t3 = dict(tensors)
    t3["IW1"] = _replace(t3["IW1"], (0, 0), np.nan)
    write_model_file(m / "nan.safetensors", t3, meta)
    raw = model.read_bytes()
    (m / "header_len.safetensors").write_bytes((2**60).to_bytes(8, "little") + raw[8:])
    write_model_file(m / "columns.safetensors", tensors, {**meta, "columns": meta["columns"][:-1] + ["Nope"]})
    sc = {**meta, "scaling": {**meta["scaling"], "input": "garbled"}}
    write_model_file(m / "scaling.safetensors", tensors, sc)


def _trajectories(root: Path):
    g = root / "good"
    assert main(["rough", "log", str(g / "log.csv"), "--out", str(g / "traj.h5")]) == 0
    t = root / "traj"
    t.mkdir()
    src = g / "traj.h5"
    tg = "trajectories/log"
    _half(src, t / "half.h5")
    (t / "text.h5").write_text("trajectories\n")
    _h5_copy(src, t / "nan.h5", lambda f: _set(f, f"{tg}/q_d", lambda a: _replace(a, (10, 0), np.nan)))
    _h5_copy(src, t / "no_rate.h5", lambda f: f[tg].attrs.__delitem__("rate_hz"))
    _h5_copy(src, t / "rate_nan.h5", lambda f: f[tg].attrs.__setitem__("rate_hz", np.nan))
    _h5_copy(src, t / "pos_1e30.h5", lambda f: _set(f, f"{tg}/q_d", lambda a: _replace(a, (slice(100, 110), 0), 1e30)))
    _h5_copy(src, t / "empty_group.h5", lambda f: f.__delitem__(tg))
    _h5_copy(src, t / "backwards.h5", lambda f: _set(f, f"{tg}/t_s", lambda a: _replace(a, 500, a[400])))
    _h5_copy(src, t / "no_qdd.h5", lambda f: f.__delitem__(f"{tg}/qdd_d"))


CONFIGS = {
    "sim_unknown.toml": TINY_SIM + "total_duration = 5.0\n",
    "sim_nested.toml": TINY_SIM + "[sensors]\ngyro_noise = 1.0\n",
    "sim_type.toml": TINY_SIM.replace("total_duration_s = 8.0", 'total_duration_s = "long"'),
    "sim_inf.toml": TINY_SIM.replace("total_duration_s = 8.0", "total_duration_s = inf"),
    "sim_nan.toml": TINY_SIM.replace("total_duration_s = 8.0", "total_duration_s = nan"),
    "sim_huge.toml": TINY_SIM.replace("total_duration_s = 8.0", "total_duration_s = 1e300"),
    "sim_negative.toml": TINY_SIM.replace("total_duration_s = 8.0", "total_duration_s = -8.0"),
    "sim_nan.json": '{"total_duration_s": 8.0, "duration_range_s": [4.0, 4.0], "min_scenarios": NaN}',
    "sim_syntax.toml": TINY_SIM + "[sensors\n",
    "sim_class.toml": TINY_SIM.replace('["random", "roll"]', '["random", "warp"]'),
    "sim_range.toml": TINY_SIM.replace("[4.0, 4.0]", "[4.0]"),
    "sim_bigint.toml": TINY_SIM.replace("min_scenarios = 2", f"min_scenarios = {2**70}"),
    "sim_rate.toml": TINY_SIM + "rate_hz = 1e9\n",
    "sim_plan.toml": TINY_SIM.replace("min_scenarios = 2", "min_scenarios = 100"),
    "sim_list.json": "[1, 2, 3]",
    "sim_noise.toml": TINY_SIM + "[sensors]\nacc_noise_ug_rthz = inf\n",
    "ds_unknown.toml": "rate = 100\n",
    "ds_inf.toml": "rate_hz = inf\n",
    "ds_rate7.toml": "rate_hz = 7.0\n",
    "ds_antialias.toml": 'antialias = "median"\n',
    "ds_filter.toml": 'filters = ["XYZ"]\n',
    "ds_dec0.toml": "decimation = 0\nrate_hz = 0\n",
    "ds_type.json": '{"rate_hz": "fast"}',
    "train_unknown.toml": "[fast]\nepoch = 3\n",
    "train_nan.toml": "[fast]\nlr = nan\n",
    "train_epochs.toml": "[fast]\nepochs = -1\n",
    "hybrid_unknown.toml": "epoch = 3\n",
    "hybrid_inf.toml": "[bias]\nacc_thr_mps2 = inf\n",
    "rep_unknown.toml": "[simulation]\ntotal_duration_s = 8.0\n",
    "rep_sim_inf.toml": "[sim]\ntotal_duration_s = inf\n",
    "rep_rate7.toml": "[dataset]\nrate_hz = 7.0\n",
    "rep_exp.toml": "[experiment]\nrepeat = 2\n",
    "rep_trainer.toml": "[experiment]\ntrainer_config = {epoch = 5}\n",
    "rep_syntax.json": '{"sim": {"total_duration_s": 8.0,}',
    "exp_unknown.toml": "[experiment]\nrepeat = 2\n",
    "exp_inf.json": '{"repeats": Infinity}',
    "map_unknown.toml": "[acc]\ncolumn = [\"ax\", \"ay\", \"az\"]\n",
    "map_columns.toml": '[acc]\ncolumns = ["ax", "ay", "az"]\n',
    "map_type.toml": '[acc]\ncolumns = "acc_x"\n',
    "map_unit.toml": '[acc]\nunit = "furlong/fortnight^2"\n',
    "map_limits.toml": "[limits]\nacc_mps2 = nan\n",
    "map_syntax.toml": "[acc\n",
    "map_axes.toml": 'axes = ["x", "y", "-z"]\n',
    "est_unknown.toml": "[estimate]\nresets = \"none\"\n",
    "init_nan.csv": "t_s,px,py,pz,vx,vy,vz\n0,0,0,0,0,0,0\n5,nan,0,0,0,0,0\n",
    "init_columns.csv": "t,x,y\n0,0,0\n",
    "rough_unknown.toml": "[rough]\nhighpass = 0.03\n",
    "flights_unknown.toml": "[flights]\ntest_flight = [\"path_01\"]\n",
    "filter_inf.toml": "[grd]\nbeta = inf\n",
    "filter_unknown.toml": "[ekf]\nsigma = 1.0\n",
    "validate_unknown.toml": "[validate]\nhorizon_s = [5.0]\n",
}


def _shared_copies(root: Path):
    r = root / "real"
    r.mkdir()
    bf = DATA / "betaflight" / "LOG00037.BFL"
    if bf.is_file():
        raw = bf.read_bytes()
        frames = 0  # the header is the run of "H ..." lines at the start; the frames follow it
        while raw.startswith(b"H ", frames):
            frames = raw.index(b"\n", frames) + 1
        (r / "LOG00037_header_cut.BFL").write_bytes(raw[: frames // 2])
        (r / "LOG00037_header_only.BFL").write_bytes(raw[:frames])
        (r / "LOG00037_zeroed.BFL").write_bytes(raw[:frames] + bytes(65536))
    trial = DATA / "broad" / "10_undisturbed_slow_translation_A.mat"
    if trial.is_file():
        _half(trial, r / "broad10_half.mat")
        d = sio.loadmat(trial, squeeze_me=True)
        d = {k: v for k, v in d.items() if not k.startswith("__")}
        d["imu_mag"] = np.asarray(d["imu_mag"]) * 10.9
        sio.savemat(r / "broad10_mag_counts.mat", d)


def make_corpus(root: Path) -> Path:
    """Write every input of :data:`CASES` under ``root`` (an empty folder)."""
    (root / "good").mkdir()
    marg = marg_from_truth(truth(duration_s=20.0, rate_hz=200.0, seed=11))
    _logs(root, marg)
    _betaflight(root, marg_from_truth(truth(duration_s=4.0, rate_hz=1000.0, seed=3)))
    _broad(root)
    _quadrotor(root)
    _database_and_models(root)
    _trajectories(root)
    cfg = root / "cfg"
    cfg.mkdir()
    (root / "good" / "sim.toml").write_text(TINY_SIM)
    for name, text in CONFIGS.items():
        (cfg / name).write_text(text)
    _file_targets(root / "unw" / "f")
    _dir_targets(root / "unw" / "d")
    _shared_copies(root)
    return root


@pytest.fixture(scope="session")
def corpus(tmp_path_factory) -> Path:
    """The corpus, generated once per session (about 10 s)."""
    return make_corpus(tmp_path_factory.mktemp("corpus"))


# ---- running one case -------------------------------------------------------------------------------

#: case id -> verdict ("clean", "traceback", "garbage", "leftover", "message"), for the summary
RESULTS: dict[str, str] = {}


def _snapshot(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


def _argv(case: Case, root: Path, out: Path) -> list[str]:
    text = case.argv.replace("{c}", str(root)).replace("{o}", str(out))
    return shlex.split(text)


def _run_inprocess(case: Case, argv: list[str], capfd) -> tuple[int, str, str]:
    capfd.readouterr()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for cat in (DeprecationWarning, PendingDeprecationWarning, ImportWarning):
            warnings.simplefilter("ignore", cat)  # hidden from users too (Python's default filters)
        try:
            rc, tb = main(argv), ""
        except Exception:
            rc, tb = -1, traceback.format_exc()
    cap = capfd.readouterr()
    err = cap.err + tb + "".join(warnings.formatwarning(w.message, w.category, w.filename, w.lineno)
                                 for w in caught)
    return rc, cap.out, err


def _run_subprocess(argv: list[str], cwd: Path) -> tuple[int, str, str]:
    r = subprocess.run(MARGNET + argv, cwd=cwd, capture_output=True, text=True, timeout=120)
    return r.returncode, r.stdout, r.stderr


def _expected_path(case: Case, root: Path) -> str | None:
    n = case.names.replace("{c}", str(root))
    return n if n.startswith("/") else None


def _verdict(case: Case, root: Path, rc: int, out: str, err: str, left: list[str]) -> tuple[str, str]:
    text = out + err
    lines = [x for x in err.splitlines() if x.strip()]
    if "Traceback" in text or rc == -1:
        return "traceback", err[-3000:]
    if rc == 0:
        return "garbage", f"exit 0 on bad input; stdout: {out[-500:]!r}"
    if left:
        return "leftover", f"left behind: {left}"
    if rc != 2:
        return "message", f"exit {rc} (expected 2): {err[-800:]!r}"
    if len(lines) != 1:
        return "message", f"{len(lines)} lines on stderr (expected 1): {err[-1500:]!r}"
    line = lines[0]
    path = _expected_path(case, root)
    if not line.startswith("error: "):
        return "message", f"does not start with 'error: ': {line!r}"
    # a path, then ': ' (or '#N: ', the log of a multi-log file)
    if path is not None and not re.match(rf"error: {re.escape(path)}(#\d+)?: ", line):
        return "message", f"does not name {path} first: {line!r}"
    if path is None and case.names not in line:
        return "message", f"does not name {case.names!r}: {line!r}"
    if case.says and case.says.lower() not in line.lower():
        return "message", f"does not say {case.says!r}: {line!r}"
    return "clean", line


def _params():
    for case in CASES:
        marks = []
        if case.xfail:
            marks.append(pytest.mark.xfail(strict=True, reason=case.xfail))
        yield pytest.param(case, id=case.id, marks=marks)


@pytest.mark.parametrize("case", list(_params()))
def test_bad_input_fails_cleanly(case: Case, corpus: Path, tmp_path: Path, monkeypatch, capfd):
    if case.shared and not Path(_expected_path(case, corpus) or "").exists():
        pytest.skip(f"its input is made from ../shared/data, which is absent or lacks the file ({DATA})")
    if case.argv.split()[0] in ("experiment", "reproduce") and not PAPER_RESULTS.is_file():
        pytest.skip(f"experiment / reproduce read the paper's numbers first: {PAPER_RESULTS} is absent")
    out, cwd = tmp_path / "out", tmp_path / "cwd"
    out.mkdir()
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    before = _snapshot(corpus)
    argv = _argv(case, corpus, out)
    if case.sub:
        rc, so, se = _run_subprocess(argv, cwd)
    else:
        rc, so, se = _run_inprocess(case, argv, capfd)
    left = [str(p.relative_to(tmp_path)) for p in (*out.rglob("*"), *cwd.rglob("*")) if not p.is_dir()]
    left += sorted(_snapshot(corpus) - before)
    verdict, detail = _verdict(case, corpus, rc, so, se, left)
    RESULTS[case.id] = verdict
    assert verdict == "clean", f"{case.id}: {verdict}: {detail}"


def test_pickle_payload_never_ran(corpus):
    assert not (corpus / PWNED).exists()


def test_corpus_summary(capsys):
    """Counts over the cases that ran in this session (all of them in a full run of this file)."""
    known = {c.id for c in CASES if c.xfail}
    ran = {k: v for k, v in RESULTS.items() if k not in known}
    counts = {k: sum(v == k for v in ran.values()) for k in ("clean", "traceback", "garbage", "leftover", "message")}
    xfails = {k: v for k, v in RESULTS.items() if k in known}
    with capsys.disabled():
        print(f"\nbad-input corpus: {len(CASES)} cases, {len(RESULTS)} run ({len(ran)} expected clean, "
              f"{len(xfails)} known failures); clean errors {counts['clean']}, tracebacks {counts['traceback']}, "
              f"silent garbage (exit 0) {counts['garbage']}, leftover files {counts['leftover']}, wrong message "
              f"{counts['message']}; known failures (strict xfail, fixes in others' code): "
              + (", ".join(f"{k} ({v})" for k, v in sorted(xfails.items())) or "none"))
    assert len({c.id for c in CASES}) == len(CASES)
