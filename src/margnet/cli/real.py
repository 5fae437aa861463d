"""Real-log commands: ``margnet rough`` (paper 2.2, and ``rough fig7``: Fig. 7), ``margnet validate``
(BROAD: model vs baselines, BROAD dataset, truth check) and ``margnet estimate``.
"""

from __future__ import annotations

from pathlib import Path

import click
import numpy as np

from margnet.cli.common import OutputDir, OutputFile, console, json_option, progress
from margnet.core.errors import ConfigError

MASK_SPIKES_HELP = ("Replace isolated samples beyond the sensors' plausible range ([limits] of the mapping: "
                    "2 x 16 g, 1.5 x 4000 deg/s, 5000 uT) by linear interpolation and count them in the "
                    "output, instead of failing.")


def _spike_note(recs) -> None:
    """Warn (stderr) about the samples spike masking replaced; the JSON outputs carry the counts."""
    from margnet.io.limits import masked_summary

    for r in recs:
        text = masked_summary(r)
        if text:
            console.print(f"[yellow]{r.source}: masked {text} by linear interpolation[/yellow]")


def _load_rough_config(path):
    """RoughConfig from a TOML/JSON file: a ``[rough]`` table if there is one, else the top level."""
    from margnet.trajectories.rough import RoughConfig

    return _load_section(RoughConfig, path, "rough")


class _DefaultGroup(click.Group):
    """A group whose first argument, when it is not a sub-command, goes to the default one (``log``)."""

    default_cmd = "log"

    def parse_args(self, ctx, args):
        if args and args[0] not in self.commands and args[0] not in ("-h", "--help"):
            args = [self.default_cmd, *args]
        return super().parse_args(ctx, args)


@click.group("rough", cls=_DefaultGroup)
def rough():
    """Rough pose estimation of real logs (paper 2.2) and Fig. 7 (2.5).

    \b
    margnet rough LOG --out traj.h5 [...]     (= margnet rough log LOG ...)
    margnet rough fig7 --data DIR --out DIR  (rough stage on original vs modelled data)
    """


@rough.command("log")
@click.argument("log", type=click.Path(dir_okay=False))
@click.option("--out", "out", required=True, type=OutputFile(),
              help="Trajectory file to write (HDF5, margnet-trajectories/1), one trajectory per log.")
@click.option("--mapping", type=click.Path(dir_okay=False), default=None,
              help="Column/unit mapping (TOML/JSON) for generic logs; [betaflight] table for blackbox scales.")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), default=None,
              help="RoughConfig (TOML/JSON, top level or a [rough] table).")
@click.option("--name", default=None, help="Trajectory name (default: the log file stem; _NN per log).")
@click.option("--mask-spikes", is_flag=True, help=MASK_SPIKES_HELP)
@json_option
def rough_log(log, out, mapping, config_path, name, mask_spikes, json_path):
    """Rough pose of a real LOG -> bench trajectory file for `margnet simulate --from`.

    Attitude by Betaflight's Mahony filter, X/Y by double integration with 0.03 Hz
    high-passes, Z by a 2 Hz complementary filter with the barometer (high-pass double
    integration without one); resampled to 1 kHz with consistent derivatives.
    """
    from margnet.core.config import to_dict
    from margnet.core.provenance import code_version, write_json_atomic
    from margnet.io.limits import resolve_limits
    from margnet.io.logs import load_mapping, log_kind, read_logs
    from margnet.io.trajectory import write_trajectories
    from margnet.trajectories.rough import rough_trajectory

    cfg = _load_rough_config(config_path)
    maps = load_mapping(mapping) if mapping else None
    limits = resolve_limits(maps[0].limits if maps else None, "mask" if mask_spikes else None)
    kind = log_kind(log)
    with progress() as pb:
        task = pb.add_task("reading log", total=1000, info=Path(log).name)
        recs = read_logs(log, maps, on_progress=lambda f: pb.update(task, completed=int(1000 * f)), limits=limits)
        pb.update(task, completed=1000)
        stem = name or Path(log).stem
        trajs, summary = [], []
        task = pb.add_task("rough estimate", total=len(recs), info="")
        for i, rec in enumerate(recs, 1):
            tname = stem if len(recs) == 1 else f"{stem}_{i:02d}"
            tr, res = rough_trajectory(rec, cfg, tname)
            plaus = rec.meta.get("plausibility", {})
            tr.meta.update({"log_kind": kind, "log_index": i, "spikes": limits.spikes,
                            "spikes_masked": plaus.get("masked", {})})
            trajs.append(tr)
            q = tr.q_d
            summary.append({"name": tname, "source": rec.source, "samples_in": rec.n, "rate_in_hz": rec.rate_hz,
                            "spikes": limits.spikes, "spikes_masked": plaus.get("masked_total", 0),
                            "plausibility": plaus,
                            "samples_out": tr.n, "duration_s": tr.duration_s, "z_mode": res.meta["z_mode"],
                            "has_mag": rec.mag_uT is not None, "has_baro": rec.baro_m is not None,
                            "range_m": [float(v) for v in np.ptp(q[:, :3], axis=0)],
                            "range_deg": [float(v) for v in np.rad2deg(np.ptp(q[:, 3:], axis=0))]})
            pb.update(task, advance=1, info=tname)
    _spike_note(recs)
    config = {"rough": to_dict(cfg), "limits": to_dict(limits)}
    if maps is not None:
        config["mapping"] = {"generic": to_dict(maps[0]), "betaflight": to_dict(maps[1])}
    write_trajectories(out, trajs, config=config, source=str(log))
    for s in summary:
        click.echo(f"{s['name']}: {s['samples_in']} samples at {s['rate_in_hz']:.1f} Hz -> {s['samples_out']} at "
                   f"{cfg.out_rate_hz:g} Hz ({s['duration_s']:.1f} s), z: {s['z_mode']}, mag: "
                   f"{'yes' if s['has_mag'] else 'no'}, range x/y/z "
                   + "/".join(f"{v:.2f}" for v in s["range_m"]) + " m, roll/pitch/yaw "
                   + "/".join(f"{v:.0f}" for v in s["range_deg"]) + " deg"
                   + (f", spikes masked: {s['spikes_masked']}" if s["spikes"] == "mask" else ""))
    console.print(f"wrote {len(trajs)} trajectories to {out}")
    if json_path:
        write_json_atomic(json_path, {"out": str(out), "code_version": code_version(), "config": config,
                                      "trajectories": summary})



def _load_section(cls, path, section: str):
    """``cls`` from a TOML/JSON file: its ``[section]`` table if there is one, else the top level; defaults without."""
    from margnet.core.config import load_config

    return cls() if path is None else load_config(cls, path, section=section)


def _trial_list(trials: str | None) -> list[str]:
    return [t.strip() for t in trials.split(",") if t.strip()] if trials else []


def _fmt3(v) -> str:
    return "   -   " if v is None else "/".join(f"{x:.2f}" for x in v)


def _fmt_r(r) -> str:
    return "  -    -    -    -  " if r is None else " ".join(f"{r[a]:5.3f}" for a in ("X", "Y", "Z", "A"))


@rough.command("fig7", short_help="Fig. 7: rough stage on original vs bench-replayed sensor data.")
@click.option("--data", "data_dir", default=None, type=click.Path(file_okay=False),
              help="Folder of BROAD trials (the 'real logs'; default $MARGNET_DATA/broad, else ../shared/data/broad).")
@click.option("--out", "out_dir", required=True, type=OutputDir(), help="Folder for the PNGs.")
@click.option("--trials", default=None, help="Comma-separated trial numbers or names (default: 10,11,14,15).")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), default=None,
              help="Fig7Config (TOML/JSON, top level or a [fig7] table: trials, seed, [rough], [sim], ...).")
@click.option("--seed", type=int, default=None, help="Seed of the simulated sensors (default: the config's, 0).")
@json_option
def fig7(data_dir, out_dir, trials, config_path, seed, json_path):
    """Fig. 7: rough estimate on original vs modelled (bench-replayed) sensor data; r, rms, N and plots."""
    data_dir = _broad_dir(data_dir)
    import dataclasses

    from margnet.core.provenance import write_json_atomic
    from margnet.paper.fig7 import Fig7Config, run_fig7

    cfg = _load_section(Fig7Config, config_path, "fig7")
    if trials:
        cfg = dataclasses.replace(cfg, trials=_trial_list(trials))
    if seed is not None:
        cfg = dataclasses.replace(cfg, seed=seed)
    with progress() as pb:
        task = pb.add_task("fig7", total=len(cfg.trials), info="")
        doc = run_fig7(data_dir, out_dir, cfg, on_trial=lambda i, n, s: pb.update(task, completed=i, total=n, info=s))
    click.echo("trial: position r X/Y/Z/A, rms A (m), N; velocity r A")
    for name, m in [*doc["trials"].items(), ("overall", doc["overall"])]:
        click.echo(f"{name}: {_fmt_r(m['r'])}, rms {m['rms_m']['A']:.3g} m, N {m['n']}; vel r {m['vel_r']['A']:.3f}")
    click.echo("paper: r 0.894, rms 18.5 m, N 598125")
    console.print(f"figures in {out_dir}")
    if json_path:
        write_json_atomic(json_path, doc)


@click.group("validate")
def validate():
    """Validate models on real recordings with ground truth (BROAD, flights with truth)."""


@validate.command("broad")
@click.argument("model", type=click.Path(dir_okay=False))
@click.option("--data", "data_dir", default=None, type=click.Path(file_okay=False),
              help="BROAD-format .mat / .hdf5 trials (default $MARGNET_DATA/broad, else ../shared/data/broad).")
@click.option("--trials", default=None, help="Comma-separated trial numbers or names (default: all with movement).")
@click.option("--unseen", is_flag=True, help="Skip trials the model was trained / early-stopped on (BROAD models).")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), default=None,
              help="ValidateConfig (TOML/JSON, top level or a [validate] table).")
@json_option
def validate_broad_cmd(model, data_dir, trials, unseen, config_path, json_path):
    """r (X, Y, Z, A) and 5-s / 10-s position errors of MODEL and EKFa, GRDa, VQFa on BROAD trials.

    r is computed in the optical truth's band (the estimates pass the same FIR as the
    Savitzky-Golay differentiation); r_raw in the JSON is without it. Position errors: median
    over windows started every second in the movement phase from the optical state. Last, the
    overall rows of `margnet evaluate` (5/10/15 s, seeded windows, + the <filter>+bias rows),
    in the JSON as overall.model.pos_err_m and overall.baselines.
    """
    data_dir = _broad_dir(data_dir)
    from margnet.core.provenance import write_json_atomic
    from margnet.real.validate import ValidateConfig, hkey, validate_broad
    from margnet.real.validate_flights import format_rows

    cfg = _load_section(ValidateConfig, config_path, "validate")
    with progress() as pb:
        task = pb.add_task("validate", total=None, info="")
        doc = validate_broad(model, data_dir, cfg, _trial_list(trials), unseen,
                             on_trial=lambda i, n, s: pb.update(task, completed=i, total=n, info=s))
    hs = [hkey(h) for h in cfg.horizons_s]
    head = f"{'method':<8} {'r X':>5} {'r Y':>5} {'r Z':>5} {'r A':>5}  " + "  ".join(
        f"{h.removeprefix('pos_err_') + ' err x/y/z (m)':>22}" for h in hs)
    for name, e in [*doc["trials"].items(), ("overall", doc["overall"])]:
        extra = f", split {e['split']}" if e.get("split") else ""
        click.echo(f"{name} ({e['samples']} samples, {e['windows']} windows{extra})")
        click.echo("  " + head)
        for m in doc["methods"]:
            click.echo(f"  {m:<8} {_fmt_r(e[m]['r'])}  " + "  ".join(f"{_fmt3(e[m][h]):>22}" for h in hs))
        click.echo(f"  {'floor':<8} {'':23}  " + "  ".join(f"{_fmt3(e['integration_floor'][h]):>22}" for h in hs))
    ov = doc["overall"]
    click.echo(f"overall rows as margnet evaluate ({ov['row_windows']} windows, the same for every method)")
    for line in format_rows(ov, cfg.row_horizons_s):
        click.echo("  " + line)
    seen = [n for n, e in doc["trials"].items() if e.get("split") in ("train", "validation")]
    if seen:
        console.print(f"[yellow]note: {len(seen)} trial(s) were in the model's training data "
                      f"(--unseen skips them)[/yellow]")
    if json_path:
        write_json_atomic(json_path, doc)


@validate.command("flights")
@click.argument("data_dir", metavar="DIR", type=click.Path(exists=False))
@click.option("--model", "model", required=True, type=click.Path(dir_okay=False), help="Model file (.safetensors).")
@click.option("--mapping", type=click.Path(dir_okay=False), default=None,
              help="Mapping file (TOML/JSON) of the logs' columns and their [truth] table (not needed for the "
                   "quadrotor layout or HDF5 logs with gt_p/gt_q).")
@click.option("--flights", default=None, help="Comma-separated flight names or numbers (default: all).")
@click.option("--unseen", is_flag=True, help="Skip flights the model was trained / early-stopped on.")
@click.option("--windows", "n_windows", type=click.IntRange(min=1), default=None,
              help="Integration windows per flight (default 100; overall: windows x flights).")
@click.option("--seed", type=int, default=None, help="Seed of the window draw (default 0).")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), default=None,
              help="FlightValidateConfig (TOML/JSON, top level or a [validate] table: horizons_s, n_windows, "
                   "seed, bias_rows, [gnss]).")
@json_option
def validate_flights_cmd(data_dir, model, mapping, flights, unseen, n_windows, seed, config_path, json_path):
    """MODEL and the filters (EKF6a, GRD6a, VQF6a, or the 9-axis ones with a magnetometer, and +bias) on flights.

    DIR: a folder of flights with truth (the layout of ../shared/data/quadrotor/horizontal,
    path_*/IMU_1.csv + GT.csv; logs with gt_p/gt_q; other layouts via --mapping). Rows as
    `margnet evaluate`: r X/Y/Z/A in the truth's band, median position error after 5/10/15 s over
    windows inside each flight's valid span, every method on the same windows; per flight and
    overall. --json writes {"flights": {NAME: {"model": ROW, "baselines": {...}}}, "overall": {...}}.
    """
    import dataclasses

    from margnet.core.provenance import write_json_atomic
    from margnet.real.validate_flights import FlightValidateConfig, format_rows, validate_flights

    cfg = _load_section(FlightValidateConfig, config_path, "validate")
    changes = {k: v for k, v in (("n_windows", n_windows), ("seed", seed)) if v is not None}
    cfg = dataclasses.replace(cfg, **changes)
    with progress() as pb:
        task = pb.add_task("validate", total=None, info="")
        doc = validate_flights(model, data_dir, cfg, mapping, _trial_list(flights), unseen,
                               on_flight=lambda i, n, s: pb.update(task, completed=i, total=n, info=s))
    for name, e in [*doc["flights"].items(), ("overall", doc["overall"])]:
        extra = f", split {e['split']}" if e.get("split") else ""
        extra += f", clock offset {e['offset_s']:+.3f} s" if "offset_s" in e else f", {e['flights']} flights"
        click.echo(f"{name} ({e['samples']} samples, {e['windows']} windows{extra})")
        for line in format_rows(e, cfg.horizons_s):
            click.echo("  " + line)
    bands = ", ".join("none" if b is None else f"{b:g} Hz" for b in doc["band_hz"])
    click.echo(f"r in the truth's band ({bands}); {doc['spec']} at {doc['rate_hz']:g} Hz")
    seen = [n for n, e in doc["flights"].items() if e.get("split") in ("train", "validation")]
    if seen:
        console.print(f"[yellow]note: {len(seen)} flight(s) were in the model's training data "
                      f"(--unseen skips them)[/yellow]")
    if json_path:
        write_json_atomic(json_path, doc)


@validate.command("broad-dataset")
@click.option("--data", "data_dir", default=None, type=click.Path(file_okay=False),
              help="Folder of BROAD trials (default $MARGNET_DATA/broad, else ../shared/data/broad).")
@click.option("--out", "out", required=True, type=OutputFile(), help="Dataset file to write (HDF5).")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), default=None,
              help="BroadDatasetConfig (TOML/JSON, top level or a [broad] table: trials, test_trials, "
                   "validation_trials, min_segment_s, [dataset], [optical]).")
@click.option("--test", "test_trials", default=None, help="Comma-separated held-out test trials.")
@click.option("--validation", "val_trials", default=None, help="Comma-separated validation trials.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the trial split (when not given).")
@json_option
def broad_dataset_cmd(data_dir, out, config_path, test_trials, val_trials, seed, json_path):
    """Build a margnet dataset (margnet-dataset/1, for `margnet train`) from BROAD trials, split by trial."""
    data_dir = _broad_dir(data_dir)
    import dataclasses

    from margnet.core.provenance import write_json_atomic
    from margnet.real.broadset import BroadDatasetConfig, build_broad_dataset

    cfg = _load_section(BroadDatasetConfig, config_path, "broad")
    changes = {}
    if test_trials is not None:
        changes["test_trials"] = _trial_list(test_trials)
    if val_trials is not None:
        changes["validation_trials"] = _trial_list(val_trials)
    try:
        cfg = dataclasses.replace(cfg, **changes)
    except ValueError as e:
        raise ConfigError(str(e)) from None
    with progress() as pb:
        task = pb.add_task("broad dataset", total=None, info="")
        s = build_broad_dataset(data_dir, out, cfg, seed,
                                on_trial=lambda i, n, name: pb.update(task, completed=i, total=n, info=name))
    for sp in ("train", "validation", "test"):
        click.echo(f"{sp}: {len(s['trials'][sp])} trials, {s['samples'][sp]} samples "
                   f"({100 * s['fractions'][sp]:.1f} %): {', '.join(t.split('_', 1)[0] for t in s['trials'][sp])}")
    console.print(f"wrote {out} ({s['rate_hz']:g} Hz, {s['wall_s']:.1f} s)")
    if json_path:
        write_json_atomic(json_path, s)


@validate.command("broad-truth")
@click.option("--data", "data_dir", default=None, type=click.Path(file_okay=False),
              help="Folder of BROAD trials (default $MARGNET_DATA/broad, else ../shared/data/broad).")
@click.option("--trials", default=None, help="Comma-separated trial numbers or names (default: all).")
@click.option("--rate", "rate_hz", type=float, default=100.0, show_default=True, help="Rate of the comparison (Hz).")
@json_option
def broad_truth_cmd(data_dir, trials, rate_hz, json_path):
    """Check the optical true acceleration against R(opt_quat) acc - g per trial (movement phase)."""
    data_dir = _broad_dir(data_dir)
    from margnet.core.provenance import code_version, write_json_atomic
    from margnet.dataset import DatasetConfig
    from margnet.features.compute import resampler
    from margnet.io.broad import list_broad_trials, read_broad
    from margnet.real.broadset import resolve_trials
    from margnet.real.optical import agreement, band_limit, imu_world_acceleration, optical_truth

    rs_cfg = DatasetConfig(rate_hz=rate_hz)
    files = resolve_trials(list_broad_trials(data_dir), _trial_list(trials))
    doc = {"data": str(data_dir), "rate_hz": rate_hz, "code_version": code_version(), "trials": {}}
    click.echo("trial: r X/Y/Z, rms x/y/z (m/s^2), mean diff x/y/z, N")
    for f in files:
        tr = read_broad(f)
        rs = resampler(tr.rate_hz, rs_cfg)
        o = optical_truth(tr.marg.t_s, tr.opt_pos, rs, quat_wxyz=tr.opt_quat, path=f)
        q_ok = np.all(np.isfinite(tr.opt_quat), axis=1)
        a = imu_world_acceleration(np.where(q_ok[:, None], tr.opt_quat, [1.0, 0.0, 0.0, 0.0]), tr.marg.acc_mps2)
        a = band_limit(rs.apply(a), rs.rate_hz)
        mv = rs.sample(tr.movement.astype(float)) > 0.5
        ag = agreement(a, o["acc_mps2"], o["valid"] & o["quat_valid"] & mv)
        ag["band_3db_hz"] = o["meta"]["band_3db_hz"]
        doc["trials"][tr.name] = ag
        rs_txt = " ".join(f"{ag['r'][k]:.4f}" for k in "XYZ")
        click.echo(f"{tr.name}: {rs_txt}, {_fmt3(ag['rms_mps2'])}, "
                   f"{_fmt3(ag['mean_mps2'])}, {ag['n']}")
    if json_path:
        write_json_atomic(json_path, doc)


@click.command("estimate")
@click.argument("log", type=click.Path(dir_okay=False))
@click.option("--model", "model", required=True, type=click.Path(dir_okay=False), help="Model file (.safetensors).")
@click.option("--out", "out_dir", required=True, type=OutputDir(),
              help="Folder for estimate.csv, estimate.h5, trajectory.tum, estimate.png.")
@click.option("--mapping", type=click.Path(dir_okay=False), default=None,
              help="Column/unit mapping (TOML/JSON) for generic logs (not needed for HDF5 ts/acc/gyr[/mag]).")
@click.option("--init", "init_path", type=click.Path(dir_okay=False), default=None,
              help="CSV t_s,px,py,pz,vx,vy,vz[,heading_rad]: integration windows restart from these states; "
                   "the first state's heading_rad (yaw, ENU) is the 6-axis filters' heading.")
@click.option("--reset", type=click.Choice(["rest", "none"]), default=None,
              help="rest: zero-velocity updates at detected rest (default); none: one window.")
@click.option("--p0", default=None, help="Initial position x,y,z (m, world ENU).")
@click.option("--v0", default=None, help="Initial velocity x,y,z (m/s, world ENU).")
@click.option("--index", type=int, default=1, show_default=True, help="Log index in a multi-log file.")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), default=None,
              help="EstimateConfig (TOML/JSON, top level or an [estimate] table).")
@click.option("--no-plot", is_flag=True, help="Skip estimate.png.")
@click.option("--mask-spikes", is_flag=True, help=MASK_SPIKES_HELP)
@json_option
def estimate(log, model, out_dir, mapping, init_path, reset, p0, v0, index, config_path, no_plot, mask_spikes,
             json_path):
    """Acceleration, velocity and position (world ENU) of LOG with a trained MODEL.

    The model's channels are computed as its dataset did (rate change, filters at the NN
    rate, IMUf); velocity and position by double integration over windows that restart at
    rest (zero velocity) or from the states of --init.
    """
    import dataclasses

    from margnet.core.provenance import write_json_atomic
    from margnet.io.betaflight import BetaflightConfig
    from margnet.io.generic import LogMapping
    from margnet.io.limits import masked_summary
    from margnet.io.logs import load_mapping
    from margnet.real.estimate import EstimateConfig, estimate_log, write_outputs

    cfg = _load_section(EstimateConfig, config_path, "estimate")
    changes = {}
    if reset is not None:
        changes["reset"] = reset
    for key, val in (("p0_m", p0), ("v0_mps", v0)):
        if val is not None:
            try:
                vec = tuple(float(x) for x in val.split(","))
            except ValueError:
                raise ConfigError(f"--{key[:2]}: expected three numbers x,y,z, got {val!r}") from None
            if len(vec) != 3:
                raise ConfigError(f"--{key[:2]}: expected three numbers x,y,z, got {val!r}")
            changes[key] = vec
    if no_plot:
        changes["plot"] = False
    cfg = dataclasses.replace(cfg, **changes)
    maps = load_mapping(mapping) if mapping else None
    if mask_spikes:
        # the reader's spike mode travels in the mapping's [limits], through estimate_log to read_log
        lm, bf = maps or (LogMapping(), BetaflightConfig())
        maps = (dataclasses.replace(lm, limits=dataclasses.replace(lm.limits, spikes="mask")), bf)
    with progress() as pb:
        task = pb.add_task("estimate", total=2, info=Path(log).name)
        res = estimate_log(log, model, cfg, maps, states=init_path, index=index)
        pb.update(task, advance=1, info="writing")
        files = write_outputs(res, out_dir, plot=cfg.plot)
        pb.update(task, advance=1)
    m = res["meta"]
    p = res["pos_m"]
    click.echo(f"{Path(log).name}: {m['samples']} samples at {m['rate_hz']:g} Hz ({m['duration_s']:.1f} s), "
               f"{m['spec']}, attitude {m['attitude']}, reset {m['reset']}: {m['windows']} windows, "
               f"{100 * m['rest_fraction']:.0f} % at rest; final position "
               + "/".join(f"{x:.2f}" for x in p[-1]) + " m")
    if m["dataset_config"]["source"] != "model file":
        console.print(f"[yellow]channels: {m['dataset_config']['source']}[/yellow]")
    masked = masked_summary(m.get("plausibility") or {})
    if masked:
        console.print(f"[yellow]{Path(log).name}: masked {masked} by linear interpolation[/yellow]")
    console.print(f"wrote {', '.join(Path(f).name for f in files.values())} to {out_dir}")
    if json_path:
        write_json_atomic(json_path, {**m, "files": files})


def _broad_dir(data_dir):
    """``--data`` or its default, the ``broad`` folder of ``$MARGNET_DATA`` (else ``../shared/data``)."""
    if data_dir is not None:
        return data_dir
    from margnet.core.paths import data_dir as default_data

    return str(default_data("broad"))
