"""``margnet simulate`` (maneuvers -> bench -> sensors -> database) and ``margnet database stats``."""

from __future__ import annotations

import json

import click

from margnet.cli.common import OutputFile, console, json_option, progress

_CONFIG_HELP = """
\b
Every knob lives in a TOML/JSON config (--config); --print-config dumps the full
default config with units. Sections:
  top level    scale, total_duration_s, duration_range_s, min_scenarios, classes, rate_hz
  [maneuvers]  intensity, max_speed_mps, max_acc_mps2, max_down_acc_mps2,
               max_yaw_rate_rads, drag_coeff (1/s range), flip_thrust_g,
               flip_duration_s, loop_speed_mps, knot_spacing_s, fit_knot_hz,
               tilt_gain (diagnostic, 1 = flat)
  [bench]      links.<joint> (mass_kg, com_m, inertia_kgm2), static_friction,
               viscous_friction, friction_vel, bandwidth_rads, control (pid_ff|pid),
               model_error, substeps, gravity_mps2
  [sensors]    ideal, gyr_* / acc_* / mag_* (noise, range, lsb, bias, scale,
               cross_axis), gyr_bias_rw_dps_rts, soft_iron, hard_iron_uT,
               baro_noise_m, baro_drift_m_rts; flight terms: vibration
               (acc_vib_mps2, gyr_vib_dps, vib_freq_hz, vib_harmonic,
               vib_motor_spread, acc/gyr_vib_broadband_*, frame_mode_hz,
               mount_freq_hz, mount_damping), gyr_g_sens_dps_per_g, temperature
               drift (gyr/acc_temp_coeff_*, temp_rise_C, temp_tau_s), mag_odr_hz,
               motor-current field (mag_motor_full_uT, mag_motor_spread,
               mag_motor_jitter, motor_jitter_hz, thrust_to_weight, arm_m,
               inertia_per_mass_m2, yaw_moment_m)
  [magnetic]   total_uT, inclination_deg, declination_deg, disturbed_share,
               dipoles, dipole_peak_uT, dipole_distance_m, bursts_per_min,
               burst_uT, burst_duration_s
Scenario classes: hover, random, elevation, roll, flip, loop, mixed.
"""


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} as TOML")


def to_toml(d: dict, prefix: str = "") -> str:
    """Minimal TOML writer for nested dicts of scalars and lists (``None`` values become comments)."""
    lines, tables = [], []
    for k, v in d.items():
        if isinstance(v, dict):
            tables.append((k, v))
        elif v is None:
            lines.append(f"# {k} = (from the scale preset)")
        else:
            lines.append(f"{k} = {_toml_value(v)}")
    out = ("\n".join(lines) + "\n") if lines else ""
    for k, v in tables:
        name = f"{prefix}{k}"
        body = to_toml(v, f"{name}.")
        if any(not isinstance(x, dict) for x in v.values()):
            out += f"\n[{name}]\n"
        out += body
    return out


@click.command("simulate", epilog=_CONFIG_HELP)
@click.option("--scale", type=click.Choice(["quick", "paper"]), default=None,
              help="quick: ~300 s in >= 8 scenarios of 20-40 s; paper: 2500 s in >= 25 scenarios of 30-180 s "
                   "(default: the config's, else quick).")
@click.option("--seed", type=int, default=0, show_default=True, help="Master seed (same seed -> same bytes).")
@click.option("--out", type=OutputFile(), default=None, help="Database file to write (HDF5).")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), default=None,
              help="SimConfig as TOML/JSON; flags override it.")
@click.option("--classes", default=None, help="Comma-separated scenario classes (default: all).")
@click.option("--from", "from_path", type=click.Path(dir_okay=False), default=None,
              help="Replay the trajectories of this file (margnet rough output) instead of maneuvers.")
@click.option("--workers", type=int, default=None,
              help="Worker processes (default: one per 600 s of data, at most the CPU count).")
@click.option("--ideal", is_flag=True, help="Ideal sensors (no errors, noise, vibration, quantisation).")
@click.option("--print-config", is_flag=True, help="Print the full resolved config as TOML and exit.")
@json_option
@click.option("--quiet", is_flag=True, help="No progress bar.")
def simulate(scale, seed, out, config_path, classes, from_path, workers, ideal, print_config, json_path, quiet):
    """Generate a MARG database: maneuvers -> 6-DOF test bench -> sensor model -> HDF5 (--out)."""
    import dataclasses

    from margnet.core.config import load_config, to_dict
    from margnet.core.errors import ConfigError
    from margnet.core.provenance import write_json_atomic
    from margnet.sim.simulate import SimConfig, run_simulation

    cfg = load_config(SimConfig, config_path) if config_path else SimConfig()
    changes = {}
    if scale is not None:
        changes["scale"] = scale
    if classes is not None:
        changes["classes"] = [c.strip() for c in classes.split(",") if c.strip()]
    if ideal:
        changes["sensors"] = dataclasses.replace(cfg.sensors, ideal=True)
    try:
        cfg = dataclasses.replace(cfg, **changes).resolved()
    except (ValueError, ConfigError) as e:
        if isinstance(e, ConfigError) and e.path is not None:
            raise
        # a problem of the file's own settings (e.g. an impossible scenario plan) names the file; of the flags not
        own = config_path is not None and _file_error(load_config, config_path) == str(e)
        raise ConfigError(str(e), config_path if own else None) from None
    if print_config:
        click.echo(to_toml(to_dict(cfg)), nl=False)
        return
    if out is None:
        raise click.UsageError("--out is required")
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers must be >= 1, got {workers}")
    trajs, source = None, "maneuvers"
    if from_path is not None:
        from margnet.io.trajectory import read_trajectories

        trajs, source = read_trajectories(from_path), f"trajectories:{from_path}"
    with progress(disable=quiet) as bar:
        task = bar.add_task("simulate", total=None, info="")

        def step(i, n, sc):
            bar.update(task, completed=i, total=n, info=sc.name)

        summary = run_simulation(cfg, seed, out, workers=workers, trajectories=trajs, source=source,
                                 on_scenario=step)
    tr = summary["tracking_rms"]
    console.print(f"wrote {out}: {summary['scenarios']} scenarios, {summary['duration_s']:.1f} s, "
                  f"{summary['samples']} samples in {summary['wall_s']:.1f} s; tracking RMS max "
                  f"{tr['max_pos_m']:.2e} m, {tr['max_ang_rad']:.2e} rad")
    if json_path:
        write_json_atomic(json_path, summary)


def _file_error(load_config, config_path) -> str | None:
    """The error of the config file itself, resolved without the command's flags (None if it resolves)."""
    from margnet.core.errors import ConfigError
    from margnet.sim.simulate import SimConfig

    try:
        load_config(SimConfig, config_path).resolved()
    except (ValueError, ConfigError) as e:
        return str(e)
    return None


@click.group("database")
def database():
    """Inspect a database: statistics, tracking, figures."""


@database.command("stats")
@click.argument("db", type=click.Path(dir_okay=False))
@click.option("--figure", "figure", type=OutputFile(), default=None,
              help="Also write a Fig. 4-like PNG (GYR, ACC, RPY for four scenario classes).")
@json_option
def stats(db, figure, json_path):
    """Acceleration std / max per axis, angular-rate and speed maxima, saturation, tracking RMS of DB."""
    from margnet.core.provenance import write_json_atomic
    from margnet.sim.stats import database_stats, fig4, format_stats

    s = database_stats(db)
    click.echo(format_stats(s))
    if figure:
        picks = fig4(db, figure)
        click.echo(f"figure {figure}: {', '.join(picks)}")
    if json_path:
        write_json_atomic(json_path, s)
