"""``margnet filters``: run the orientation filters, tune their gains, BROAD error table."""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import click

from margnet.cli.common import OutputDir, OutputFile, console, json_option, progress

#: BROAD's TAGP gain for Madgwick (reference_madgwick_average_rmse.json, grid index 11).
BROAD_BETA = 0.12
TABLE_FILTERS = ("EKF", "GRD", "VQF")


def _load_filter_config(path):
    from margnet.core.config import load_config
    from margnet.filters import FilterConfig

    return FilterConfig() if path is None else load_config(FilterConfig, path)


@click.group("filters")
def filters():
    """Orientation filters (EKF, GRD, VQF): run, tune, BROAD table."""


# --- broad -------------------------------------------------------------------------------


def broad_table(data_dir, fcfg, beta: float = BROAD_BETA, show_progress: bool = True):
    """Errors of EKF / GRD / VQF on every BROAD trial of ``data_dir``.

    Returns ``(result, extra)``: ``result`` is the contract JSON
    ``{"trials": {T: {F: {total, heading, inclination}}}, "mean": {F: {...}}}``; ``extra``
    holds, per trial, GRD run as Madgwick's 2011 C code (``GRD-C``) and the benchmark's
    published Madgwick errors at the same ``beta`` when ``reference_madgwick_per_trial.mat``
    is in the folder and ``beta`` is on its grid.
    """
    import numpy as np

    from margnet.filters import GRDConfig, run_filter
    from margnet.filters.metrics import METRICS, broad_rmse
    from margnet.io.broad import list_broad_trials, read_broad, read_reference_results

    files = list_broad_trials(data_dir)
    fcfg.grd = GRDConfig(beta=beta, legacy_c_field=False)
    legacy = GRDConfig(beta=beta, legacy_c_field=True)
    ref, ref_i = None, None
    ref_path = Path(data_dir) / "reference_madgwick_per_trial.mat"
    if ref_path.is_file():
        ref = read_reference_results(ref_path)
        grid = ref["params"].get("beta", np.array([]))
        hit = np.flatnonzero(np.isclose(grid, beta, rtol=0, atol=1e-9))
        ref_i = int(hit[0]) if hit.size else None
    trials, extra = {}, {}
    with progress(disable=not show_progress) as bar:
        task = bar.add_task("BROAD", total=len(files), info="")
        for f in files:
            tr = read_broad(f)
            bar.update(task, info=tr.name)
            row = {}
            for name in TABLE_FILTERS:
                rec = run_filter(name, tr.marg, fcfg)
                row[name] = broad_rmse(rec.quat_wxyz, tr.opt_quat, tr.movement, tr.name)
            trials[tr.name] = row
            q = run_filter("GRD", tr.marg, legacy).quat_wxyz
            ex = {"GRD-C": broad_rmse(q, tr.opt_quat, tr.movement, tr.name)}
            if ref is not None and ref_i is not None and tr.name in ref["trials"]:
                ex["published"] = {m: float(ref["trials"][tr.name][m][ref_i]) for m in METRICS}
            extra[tr.name] = ex
            bar.advance(task)
    mean = {name: {m: float(np.mean([trials[t][name][m] for t in trials])) for m in METRICS}
            for name in TABLE_FILTERS}
    return {"trials": trials, "mean": mean}, extra


def _rows(result, extra):
    from margnet.filters.metrics import METRICS

    head = ["trial"] + [f"{f} {m}" for f in TABLE_FILTERS for m in METRICS]
    head += [f"GRD-C {m}" for m in METRICS] + [f"published {m}" for m in METRICS]
    rows = []
    for t, row in result["trials"].items():
        r = [t] + [row[f][m] for f in TABLE_FILTERS for m in METRICS]
        for k in ("GRD-C", "published"):
            r += [extra[t].get(k, {}).get(m, math.nan) for m in METRICS]
        rows.append(r)
    mean = ["mean"] + [result["mean"][f][m] for f in TABLE_FILTERS for m in METRICS]
    for k in ("GRD-C", "published"):
        vals = [[extra[t][k][m] for t in extra if k in extra[t]] for m in METRICS]
        mean += [sum(v) / len(v) if v and len(v) == len(extra) else math.nan for v in vals]
    rows.append(mean)
    return head, rows


def _fmt(v) -> str:
    return "" if isinstance(v, float) and math.isnan(v) else (f"{v:.3f}" if isinstance(v, float) else str(v))


def table_csv(result, extra) -> str:
    """CSV text of the BROAD table (deg; GRD-C and published columns included)."""
    head, rows = _rows(result, extra)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(head)
    for r in rows:
        w.writerow([_fmt(v) for v in r])
    return buf.getvalue()


def table_markdown(result, extra, beta: float) -> str:
    """Markdown text of the BROAD table (total / heading / inclination RMSE, deg)."""
    head, rows = _rows(result, extra)
    out = [f"BROAD orientation RMSE (deg) over movement phases; GRD beta = {beta:g}; GRD-C = GRD with "
           "Madgwick's 2011 C-code field reference; published = the benchmark's Madgwick results at the "
           "same beta.", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        cells = [_fmt(v) for v in r]
        if r[0] == "mean":
            cells = [f"**{c}**" if c else c for c in cells]
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def _cell(d) -> str:
    return "" if d is None else " / ".join(f"{d[m]:.2f}" for m in ("total", "heading", "inclination"))


@filters.command("broad")
@click.option("--data", "data_dir", type=click.Path(file_okay=False), default=None,
              help="BROAD-format .mat / .hdf5 trials (default $MARGNET_DATA/broad, else ../shared/data/broad).")
@json_option
@click.option("--out", "out_dir", type=OutputDir(), default=None,
              help="Folder for broad_table.csv / .md (default: next to --json; none written without either).")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), default=None,
              help="FilterConfig TOML/JSON ([ekf], [grd], [vqf]); default: the tuned defaults.")
@click.option("--beta", type=float, default=BROAD_BETA, show_default=True,
              help="GRD gain for this table (0.12 = BROAD's best common Madgwick gain, so GRD compares "
                   "directly with the published results).")
@click.option("--no-progress", is_flag=True, help="Hide the progress bar.")
def broad_cmd(data_dir, json_path, out_dir, config_path, beta, no_progress):
    """EKF / GRD / VQF total, heading and inclination RMSE on BROAD trials (BROAD's own metric)."""
    from rich.console import Console
    from rich.table import Table

    from margnet.core.errors import ConfigError
    from margnet.core.provenance import write_json_atomic, write_text_atomic
    from margnet.filters.common import check_gain

    beta = check_gain("--beta", beta)
    if beta == 0:
        raise ConfigError("--beta must be > 0")
    fcfg = _load_filter_config(config_path)
    if data_dir is None:
        from margnet.core.paths import data_dir as default_data

        data_dir = default_data("broad")
    result, extra = broad_table(data_dir, fcfg, beta, show_progress=not no_progress)
    t = Table(title=f"BROAD RMSE (deg) total / heading / inclination, GRD beta={beta:g}")
    cols = (*TABLE_FILTERS, "GRD-C", "published")
    t.add_column("trial")
    for c in cols:
        t.add_column(c, justify="right")
    for trial, row in result["trials"].items():
        cells = [row[f] for f in TABLE_FILTERS] + [extra[trial].get(k) for k in ("GRD-C", "published")]
        t.add_row(trial, *[_cell(c) for c in cells])
    _, rows = _rows(result, extra)
    m = rows[-1][1:]
    t.add_row("mean", *[" / ".join(_fmt(v) for v in m[3 * i:3 * i + 3]) for i in range(len(cols))], style="bold")
    # the table is ~150 columns wide: keep it unwrapped when stderr is a narrow pipe
    Console(stderr=True, width=max(console.width, 150)).print(t)
    if json_path:
        write_json_atomic(json_path, result)
    dest = Path(out_dir) if out_dir else (Path(json_path).parent if json_path else None)
    if dest is not None:
        write_text_atomic(dest / "broad_table.csv", table_csv(result, extra))
        write_text_atomic(dest / "broad_table.md", table_markdown(result, extra, beta))
        console.print(f"wrote {dest / 'broad_table.csv'}, {dest / 'broad_table.md'}")


# --- tune --------------------------------------------------------------------------------


@filters.command("tune")
@click.option("--db", "db_path", type=click.Path(dir_okay=False), required=True,
              help="Database from `margnet simulate`.")
@click.option("--out", "out_path", type=OutputFile(), default="filters_tuned.toml", show_default=True,
              help="Tuned FilterConfig (TOML); the full grid goes to the same name with .json.")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), default=None,
              help="TuneConfig TOML/JSON (grids, rate_hz, skip_s, max_scenarios).")
@click.option("--no-progress", is_flag=True, help="Hide the progress bar.")
def tune_cmd(db_path, out_path, config_path, no_progress):
    """Choose GRD beta and EKF noise levels by grid search on simulated data (orientation RMSE vs truth)."""
    from margnet.core.config import load_config
    from margnet.core.provenance import code_version, write_json_atomic, write_text_atomic
    from margnet.paper.tune import TuneConfig, config_toml, tune

    cfg = TuneConfig() if config_path is None else load_config(TuneConfig, config_path)
    with progress(disable=no_progress) as bar:
        tasks = {}

        def cb(stage, done, total):
            if stage not in tasks:
                tasks[stage] = bar.add_task(f"tune {stage}", total=total, info="")
            bar.update(tasks[stage], completed=done)

        fc, report = tune(db_path, cfg, cb)
    report["code_version"] = code_version()
    header = (f"# margnet filters tune --db {db_path}\n# code_version {report['code_version']}\n"
              f"# GRD rmse {report['grd']['best']['rmse_deg']:.4f} deg, EKF rmse "
              f"{report['ekf']['best']['rmse_deg']:.4f} deg at {report['rate_hz']:g} Hz over "
              f"{len(report['scenarios'])} scenarios\n")
    write_text_atomic(out_path, header + config_toml(fc))
    write_json_atomic(Path(out_path).with_suffix(".json"), report)
    b, e = report["grd"]["best"], report["ekf"]["best"]
    console.print(f"GRD: beta={b['beta']:g} -> {b['rmse_deg']:.3f} deg (defaults: {report['defaults']['grd']:.3f})")
    console.print(f"EKF: gyro={e['gyro_noise']:g} bias={e['bias_noise']:g} acc={e['acc_noise']:g} "
                  f"mag={e['mag_noise']:g} -> {e['rmse_deg']:.3f} deg (defaults: {report['defaults']['ekf']:.3f})")
    console.print(f"wrote {out_path} and {Path(out_path).with_suffix('.json')}")


# --- run ---------------------------------------------------------------------------------


def _load_input(db_path, scenario, broad_path, log_path, spikes=None):
    """(MargRecord, description) from exactly one of the sources; ``spikes`` = the readers' spike mode."""
    from margnet.core.errors import ConfigError

    given = [x is not None for x in (db_path, broad_path, log_path)]
    if sum(given) != 1:
        raise ConfigError("give exactly one input: --db (with --scenario), --broad or --log")
    if db_path is not None:
        if spikes is not None:
            raise ConfigError("--mask-spikes only applies to --broad and --log (a database is simulated)")
        from margnet.io.database import open_database

        with open_database(db_path) as db:
            name = scenario if scenario is not None else db.names[0]
            return db.load(name).marg, f"{db_path}#{name}"
    if scenario is not None:
        raise ConfigError("--scenario only applies to --db")
    if broad_path is not None:
        from margnet.io.broad import read_broad

        return read_broad(broad_path, spikes=spikes).marg, str(broad_path)
    from margnet.io.logs import read_log

    return read_log(log_path, spikes=spikes), str(log_path)


@filters.command("run")
@click.option("--db", "db_path", type=click.Path(dir_okay=False), default=None, help="Database file.")
@click.option("--scenario", default=None, help="Scenario of --db (default: the first).")
@click.option("--broad", "broad_path", type=click.Path(dir_okay=False), default=None, help="A BROAD .mat/.hdf5 trial.")
@click.option("--log", "log_path", type=click.Path(dir_okay=False), default=None,
              help="A MARG log: generic HDF5 ts/acc/gyr/mag or CSV (margnet.io.generic), Betaflight, BROAD.")
@click.option("--filter", "names", multiple=True, default=TABLE_FILTERS, show_default=True,
              help="Filter(s) to run: EKF GRD VQF EKF6 GRD6 VQF6 (repeat the option).")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), default=None,
              help="FilterConfig TOML/JSON.")
@click.option("--out", "out_path", type=OutputFile(), required=True, help="Output HDF5 file.")
@click.option("--mask-spikes", is_flag=True,
              help="Replace isolated samples of --broad / --log beyond the sensors' plausible range (2 x 16 g, "
                   "1.5 x 4000 deg/s, 5000 uT) by linear interpolation and count them, instead of failing.")
@json_option
def run_cmd(db_path, scenario, broad_path, log_path, names, config_path, out_path, mask_spikes, json_path):
    """Run filters on one recording and write quaternions, Euler angles and external acceleration (HDF5)."""
    import numpy as np

    from margnet.core.config import to_dict
    from margnet.core.errors import ConfigError
    from margnet.core.provenance import code_version, write_json_atomic
    from margnet.filters import FILTERS, run_filter
    from margnet.io.h5 import h5_create, put, put_json_attr

    bad = [n for n in names if n not in FILTERS]
    if bad:
        raise ConfigError(f"unknown filter {bad[0]!r} (valid: {', '.join(FILTERS)})")
    fcfg = _load_filter_config(config_path)
    marg, source = _load_input(db_path, scenario, broad_path, log_path, "mask" if mask_spikes else None)
    plaus = marg.meta.get("plausibility")
    recs = [run_filter(n, marg, fcfg) for n in dict.fromkeys(names)]
    with h5_create(out_path) as f:
        f.attrs["format"] = "margnet-orientation/1"
        f.attrs["code_version"] = code_version()
        f.attrs["source"] = source
        f.attrs["rate_hz"] = float(marg.rate_hz)
        f.attrs["seed"] = -1  # deterministic filters: no random draws
        put_json_attr(f, "config", to_dict(fcfg))
        if plaus is not None:
            put_json_attr(f, "plausibility", plaus)
        put(f, "t_s", np.asarray(marg.t_s, dtype=np.float64), unit="s")
        for r in recs:
            g = f.create_group(r.name)
            put(g, "quat_wxyz", r.quat_wxyz, unit="1", frame="body FLU -> world ENU, [w, x, y, z], w >= 0")
            put(g, "euler_rad", r.euler_rad, unit="rad", convention="ZYX [roll, pitch, yaw], frames.quat_to_euler")
            put(g, "acc_ext_mps2", r.acc_ext_mps2, unit="m/s2", frame="world ENU, gravity removed (eq. 7)")
    summary = {"out": str(out_path), "source": source, "n": marg.n, "rate_hz": marg.rate_hz,
               "filters": [r.name for r in recs]}
    if plaus is not None:
        summary.update(spikes=plaus["spikes"], spikes_masked=plaus["masked_total"], plausibility=plaus)
        if plaus["masked_total"]:
            from margnet.io.limits import masked_summary

            console.print(f"[yellow]{source}: masked {masked_summary(plaus)} by linear interpolation[/yellow]")
    if json_path:
        write_json_atomic(json_path, summary)
    console.print(f"wrote {out_path}: {', '.join(summary['filters'])} on {marg.n} samples of {source}")
    click.echo(json.dumps(summary))
