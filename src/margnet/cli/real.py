"""Real-log commands: ``margnet rough`` (paper section 2.2).

``validate`` and ``estimate`` (issue 7, second half) will live here too; they are
registered in ``margnet.cli.COMMANDS`` and appear once their functions exist.
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import click
import numpy as np

from ..errors import ConfigError
from .common import console, json_option, progress


def _load_rough_config(path):
    """RoughConfig from a TOML/JSON file: a ``[rough]`` table if there is one, else the top level."""
    from ..config import load_config
    from ..rough import RoughConfig

    if path is None:
        return RoughConfig()
    p = Path(path)
    try:
        raw = p.read_bytes()
        data = json.loads(raw) if p.suffix.lower() == ".json" else tomllib.loads(raw.decode("utf-8"))
    except OSError as e:
        raise ConfigError(f"cannot read config: {e.strerror}", p) from None
    except (json.JSONDecodeError, tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise ConfigError(f"not valid {p.suffix.lstrip('.') or 'TOML'}: {e}", p) from None
    return load_config(RoughConfig, p, section="rough" if isinstance(data, dict) and "rough" in data else None)


@click.command("rough")
@click.argument("log", type=click.Path(dir_okay=False))
@click.option("--out", "out", required=True, type=click.Path(dir_okay=False),
              help="Trajectory file to write (HDF5, margnet-trajectories/1), one trajectory per log.")
@click.option("--mapping", type=click.Path(dir_okay=False), default=None,
              help="Column/unit mapping (TOML/JSON) for generic logs; [betaflight] table for blackbox scales.")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), default=None,
              help="RoughConfig (TOML/JSON, top level or a [rough] table).")
@click.option("--name", default=None, help="Trajectory name (default: the log file stem; _NN per log).")
@json_option
def rough(log, out, mapping, config_path, name, json_path):
    """Rough pose of a real LOG -> bench trajectory file for `margnet simulate --from`.

    Attitude by Betaflight's Mahony filter, X/Y by double integration with 0.03 Hz
    high-passes, Z by a 2 Hz complementary filter with the barometer (high-pass double
    integration without one); resampled to 1 kHz with consistent derivatives.
    """
    from ..config import to_dict
    from ..io.logs import load_mapping, log_kind, read_logs
    from ..io.trajectory import write_trajectories
    from ..provenance import code_version, write_json_atomic
    from ..rough import rough_trajectory

    cfg = _load_rough_config(config_path)
    maps = load_mapping(mapping) if mapping else None
    kind = log_kind(log)
    with progress() as pb:
        task = pb.add_task("reading log", total=1000, info=Path(log).name)
        recs = read_logs(log, maps, on_progress=lambda f: pb.update(task, completed=int(1000 * f)))
        pb.update(task, completed=1000)
        stem = name or Path(log).stem
        trajs, summary = [], []
        task = pb.add_task("rough estimate", total=len(recs), info="")
        for i, rec in enumerate(recs, 1):
            tname = stem if len(recs) == 1 else f"{stem}_{i:02d}"
            tr, res = rough_trajectory(rec, cfg, tname)
            tr.meta.update({"log_kind": kind, "log_index": i})
            trajs.append(tr)
            q = tr.q_d
            summary.append({"name": tname, "source": rec.source, "samples_in": rec.n, "rate_in_hz": rec.rate_hz,
                            "samples_out": tr.n, "duration_s": tr.duration_s, "z_mode": res.meta["z_mode"],
                            "has_mag": rec.mag_uT is not None, "has_baro": rec.baro_m is not None,
                            "range_m": [float(v) for v in np.ptp(q[:, :3], axis=0)],
                            "range_deg": [float(v) for v in np.rad2deg(np.ptp(q[:, 3:], axis=0))]})
            pb.update(task, advance=1, info=tname)
    config = {"rough": to_dict(cfg)}
    if maps is not None:
        config["mapping"] = {"generic": to_dict(maps[0]), "betaflight": to_dict(maps[1])}
    write_trajectories(out, trajs, config=config, source=str(log))
    for s in summary:
        click.echo(f"{s['name']}: {s['samples_in']} samples at {s['rate_in_hz']:.1f} Hz -> {s['samples_out']} at "
                   f"{cfg.out_rate_hz:g} Hz ({s['duration_s']:.1f} s), z: {s['z_mode']}, mag: "
                   f"{'yes' if s['has_mag'] else 'no'}, range x/y/z "
                   + "/".join(f"{v:.2f}" for v in s["range_m"]) + " m, roll/pitch/yaw "
                   + "/".join(f"{v:.0f}" for v in s["range_deg"]) + " deg")
    console.print(f"wrote {len(trajs)} trajectories to {out}")
    if json_path:
        write_json_atomic(json_path, {"out": str(out), "code_version": code_version(), "config": config,
                                      "trajectories": summary})

