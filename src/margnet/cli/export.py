"""``margnet export MODEL [--c DIR] [--onnx PATH] [--chain/--no-chain] [--json PATH]``: paper networks
(network + chain) and the default estimator (``margnet.export.hybrid``)."""

from __future__ import annotations

import click

from margnet.cli.common import OutputDir, OutputFile, console, json_option, progress


def _say(key: str, value) -> None:
    """One ``key value`` line on stdout (the parseable report)."""
    if isinstance(value, float):
        value = f"{value:.4g}"
    click.echo(f"{key} {value}")


@click.command("export")
@click.argument("model", type=click.Path(dir_okay=False))
@click.option("--c", "c_dir", type=OutputDir(), default=None,
              help="Write margnet_model.h/.c (and the chain files) into DIR.")
@click.option("--onnx", "onnx_path", type=OutputFile(), default=None, help="Write an ONNX graph to PATH.")
@click.option("--onnx-dtype", type=click.Choice(["float32", "float64"]), default="float32", show_default=True,
              help="Element type of the ONNX graph.")
@click.option("--chain/--no-chain", default=True, show_default=True,
              help="Also write the onboard chain (decimation, filters, IMUf, network) with --c.")
@click.option("--dataset", "dataset_path", type=click.Path(dir_okay=False), default=None,
              help="Dataset file whose build settings the chain reproduces (default: the model's own, if present).")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), default=None,
              help="DatasetConfig TOML/JSON for the chain instead of a dataset file.")
@click.option("--raw-rate", "raw_rate_hz", type=float, default=None,
              help="Raw sensor rate in Hz (default: the dataset's, else 1000).")
@click.option("--verify/--no-verify", default=True, show_default=True,
              help="Check the C code (gcc) and the ONNX graph (onnxruntime) against Python.")
@click.option("--bench/--no-bench", default=True, show_default=True,
              help="Time the C forward pass, EKF and GRD steps and the chain (gcc -O2).")
@click.option("--iterations", type=int, default=200000, show_default=True, help="Calls per timing repetition.")
@json_option
@click.option("--quiet", is_flag=True, help="No progress bar.")
def export(model, c_dir, onnx_path, onnx_dtype, chain, dataset_path, config_path, raw_rate_hz, verify, bench,
           iterations, json_path, quiet):
    """Export MODEL (a .safetensors model file) to C99 and/or ONNX and report its cost.

    Prints ``key value`` lines: ``parameters``, ``weight_bytes`` (float32), ``flops``
    (counted from the generated C), the paper's figures, and with --c: ``state_bytes``,
    the C-vs-Python errors, ns per call on this machine and object sizes (host, and
    Cortex-M4 when arm-none-eabi-gcc is installed). The default estimator (a model trained
    without --arch) is exported as a whole to margnet_hybrid.h/.c (no ONNX).
    """
    import math
    from pathlib import Path

    from margnet.core.errors import ConfigError, ModelFileError
    from margnet.core.provenance import code_version, write_json_atomic
    from margnet.export import c_model as xc
    from margnet.export import cbuild as xb
    from margnet.export import chain as xch
    from margnet.export import csource as xs
    from margnet.export import verify as xv
    from margnet.nn import Estimator

    if iterations < 1:
        raise ConfigError("--iterations must be >= 1")
    if raw_rate_hz is not None and not (math.isfinite(raw_rate_hz) and raw_rate_hz > 0):
        raise ConfigError(f"--raw-rate: must be a positive, finite rate in Hz, got {raw_rate_hz:g}")
    est = Estimator.load(model)
    if est.kind == "hybrid":
        _export_hybrid(est, model, c_dir, onnx_path, chain, dataset_path, config_path, raw_rate_hz, verify, bench,
                       iterations, json_path, quiet)
        return
    if est.kind != "network":
        raise ModelFileError(f"model kind {est.kind!r} has no export", model)
    cm = xc.model_code(est, source=Path(model).name)
    summary: dict = {"model": str(model), "arch": est.arch.label, "spec": est.spec, "code_version": code_version(),
                     "parameters": cm.parameters, "weight_bytes": cm.weight_bytes, "const_bytes": cm.const_bytes,
                     "flops": cm.flops, "flops_paper_convention": cm.flops_paper, "flops_nn_lean": cm.flops_lean,
                     "flops_executed": cm.flops_executed, "stack_bytes": cm.stack_bytes, "paper": dict(xc.PAPER),
                     "files": []}
    _say("parameters", cm.parameters)
    _say("weight_bytes", cm.weight_bytes)
    _say("flops", cm.flops)
    _say("flops_paper_convention", cm.flops_paper)
    _say("flops_nn_lean", cm.flops_lean)
    _say("flops_executed", cm.flops_executed)
    _say("const_bytes", cm.const_bytes)
    _say("stack_bytes", cm.stack_bytes)
    p = xc.PAPER
    click.echo(f"paper CFNN2H34 parameters {p['parameters']} weight_bytes {p['weight_bytes']} flops {p['flops']} "
               f"(network {p['ekf_speedup']:.0%} faster than the EKF, MATLAB)")
    cc = xb.find_cc()
    steps = int(bool(c_dir)) * (1 + 2 * verify + bench + 2) + int(bool(onnx_path)) * (1 + verify)
    with progress(disable=quiet) as bar:
        task = bar.add_task("export", total=max(steps, 1), info="")

        def step(info: str) -> None:
            bar.update(task, advance=1, info=info)

        if c_dir:
            files = dict(cm.files)
            settings = ch_code = None
            if chain:
                settings = xch.settings_for(est, dataset_path, config_path, raw_rate_hz)
                ch_code = xch.chain_code(est, cm, settings)
                files.update(ch_code.files)
                summary["chain"] = {"settings_source": settings.source, "raw_rate_hz": settings.raw_rate_hz,
                                    "decimation": settings.factor, "rate_hz": settings.rate_hz,
                                    "antialias": settings.dataset.antialias, "uses": ch_code.uses,
                                    "state_bytes": ch_code.state_bytes}
            paths = xb.write_files(files, c_dir)
            summary["files"] += [str(q) for q in paths]
            for q in paths:
                click.echo(f"wrote {q}")
            step("C files")
            if ch_code is not None:
                _say("state_bytes", ch_code.state_bytes)
                click.echo(f"chain settings: {settings.source}; {settings.raw_rate_hz:g} Hz / {settings.factor} "
                           f"({settings.dataset.antialias}) -> {settings.rate_hz:g} Hz")
            if cc is None:
                console.print("[yellow]no C compiler (gcc) found: C verification, timing and sizes skipped")
                summary["c_checks"] = "skipped: no gcc"
            else:
                if verify:
                    err = xb.run_selftest(c_dir, cc)
                    summary["selftest_max_rel_err"] = err
                    _say("selftest_max_rel_err", f"{err:.2e}")
                    step("self-test")
                    if ch_code is not None:
                        r = xv.verify_chain(est, settings, c_dir, cc=cc)
                        summary["chain_check"] = r
                        _say("chain_max_rel_err", f"{r['max_rel_err']:.2e}")
                        _say("chain_state_bytes_compiled", r["state_bytes"])
                        if r["max_rel_err"] > xch.CHAIN_RTOL:
                            raise xs.ExportError(f"C chain differs from Python over {r['seconds']:g} s: "
                                                 f"relative error {r['max_rel_err']:.2e} > {xch.CHAIN_RTOL:g}")
                    step("chain check")
                if bench:
                    src = xv.bench_source(cm, ch_code, settings or xch.settings_for(est, dataset_path, config_path,
                                                                                      raw_rate_hz))
                    # the EKF / GRD steps are timed in the same build even when the chain is not exported
                    t = xb.measure(c_dir, src, cc, iterations, extra_files=xch.filters_files())
                    summary["timing_ns"] = t
                    for k in ("forward_ns", "ekf_ns", "grd_ns", "chain_raw_ns"):
                        if k in t:
                            _say(k, round(t[k], 1))
                    if t.get("ekf_ns"):
                        ratio = t["forward_ns"] / t["ekf_ns"]
                        summary["forward_over_ekf"] = ratio
                        _say("forward_over_ekf", round(ratio, 2))
                    step("timing")
                _object_sizes(c_dir, cc, summary, {"model": "model", "chain": "chain"}, step)
        if onnx_path:
            from margnet.export import onnx as xo

            q = xo.write_onnx(est, onnx_path, onnx_dtype)
            summary["files"].append(str(q))
            summary["onnx"] = {"path": str(q), "dtype": onnx_dtype, "opset": xo.OPSET}
            click.echo(f"wrote {q}")
            step("ONNX")
            if verify:
                err = xo.check_onnx(est, q, cm.test_in)
                summary["onnx"]["max_rel_err"] = err
                _say("onnx_max_rel_err", f"{err:.2e}")
                tol = xo.ONNX_RTOL if onnx_dtype == "float32" else 1e-12
                if err > tol:
                    raise xs.ExportError(f"ONNX graph differs from Python: relative error {err:.2e} > {tol:g}")
                step("onnxruntime")
    if json_path:
        write_json_atomic(json_path, summary)


def _export_hybrid(est, model, c_dir, onnx_path, chain, dataset_path, config_path, raw_rate_hz, verify, bench,
                   iterations, json_path, quiet) -> None:
    """The default estimator: ``margnet_filters.h/.c``, ``margnet_hybrid.h/.c`` (+ the CFNN part's
    ``margnet_model.h/.c``), its figures and the C-vs-Python check (docs/export.md)."""
    from pathlib import Path

    from margnet.core.provenance import code_version, write_json_atomic
    from margnet.export import cbuild as xb
    from margnet.export import chain as xch
    from margnet.export import csource as xs
    from margnet.export import hybrid as xh
    from margnet.export import hybrid_verify as xhv

    if onnx_path:
        raise xs.ExportError("the default estimator has no ONNX export: its filters, bias handler and barometric "
                             "Kalman filter are sequential state machines, not an ONNX graph (use --c DIR)")
    if not chain:
        raise xs.ExportError("the default estimator is exported as a whole (filters, bias handling, correction): "
                             "--no-chain does not apply")
    settings = xch.settings_for(est, dataset_path, config_path, raw_rate_hz)
    code = xh.hybrid_code(est, settings, source=Path(model).name)
    py_flops = est.flops_breakdown()
    summary: dict = {"model": str(model), "estimator": "hybrid", "label": est.label, "spec": est.spec,
                     "code_version": code_version(), "parameters": est.n_params, "weight_bytes": 4 * est.n_params,
                     "flops": code.flops_total, "flops_python": est.flops, "flops_stages": code.flops,
                     "flops_python_stages": py_flops,
                     "flop_calls": [{"stage": st, "function": fn, "flops": f, "calls": n}
                                    for st, fn, f, n in code.flop_calls],
                     "uses": code.uses, "calibration": code.calibration, "state_bytes": code.state_bytes,
                     "chain": {"settings_source": settings.source, "raw_rate_hz": settings.raw_rate_hz,
                               "decimation": settings.factor, "rate_hz": settings.rate_hz,
                               "antialias": settings.dataset.antialias}, "files": []}
    _say("estimator", "hybrid")
    _say("parameters", est.n_params)
    _say("weight_bytes", 4 * est.n_params)
    _say("flops", code.flops_total)
    _say("flops_python", est.flops)
    for stage in dict.fromkeys([*py_flops, *code.flops]):
        _say(f"flops_{stage}", f"{code.flops.get(stage, 0)} (python {py_flops.get(stage, 0)})")
    _say("state_bytes", code.state_bytes)
    click.echo(f"chain settings: {settings.source}; {settings.raw_rate_hz:g} Hz / {settings.factor} "
               f"({settings.dataset.antialias}) -> {settings.rate_hz:g} Hz")
    if c_dir:
        cc = xb.find_cc()
        steps = 1 + (2 * verify + bench + 2 if cc else 0)
        with progress(disable=quiet) as bar:
            task = bar.add_task("export", total=steps, info="")

            def step(info: str) -> None:
                bar.update(task, advance=1, info=info)

            paths = xb.write_files(code.files, c_dir)
            summary["files"] = [str(q) for q in paths]
            for q in paths:
                click.echo(f"wrote {q}")
            step("C files")
            if cc is None:
                console.print("[yellow]no C compiler (gcc) found: C verification, timing and sizes skipped")
                summary["c_checks"] = "skipped: no gcc"
            else:
                if verify:
                    if code.model is not None:
                        err = xb.run_selftest(c_dir, cc)
                        summary["selftest_max_rel_err"] = err
                        _say("selftest_max_rel_err", f"{err:.2e}")
                    step("self-test")
                    r = xhv.verify_hybrid(est, settings, c_dir, cc=cc)
                    summary["hybrid_check"] = r
                    _say("hybrid_max_rel_err", f"{r['max_rel_err']:.2e}")
                    _say("hybrid_max_abs_err", f"{r['max_abs_err']:.2e}")
                    _say("hybrid_base_max_abs_err", f"{r['a0_max_abs_err']:.2e}")
                    cal = r["calibrated_at"]
                    _say("calibrated_at", f"{cal['c']} (python {cal['python']})")
                    _say("state_bytes_compiled", r["state_bytes"])
                    if r["max_rel_err"] > xh.HYBRID_RTOL or r["max_abs_err"] > xh.HYBRID_ATOL:
                        raise xs.ExportError(f"C estimator differs from Python over {r['seconds']:g} s: relative "
                                             f"{r['max_rel_err']:.2e} (limit {xh.HYBRID_RTOL:g}), absolute "
                                             f"{r['max_abs_err']:.2e} m/s2 (limit {xh.HYBRID_ATOL:g})")
                    if cal["c"] != cal["python"]:
                        raise xs.ExportError(f"C bias calibration starts at NN sample {cal['c']}, Python's at "
                                             f"{cal['python']}")
                    step("C vs Python")
                if bench:
                    t = xb.measure(c_dir, xhv.bench_source(settings), cc, iterations)
                    summary["timing_ns"] = t
                    _say("hybrid_raw_ns", round(t["hybrid_raw_ns"], 1))
                    _say("hybrid_per_output_ns", round(t["hybrid_raw_ns"] * settings.factor, 1))
                    step("timing")
                _object_sizes(c_dir, cc, summary, {"model": "cfnn", "chain": "hybrid"}, step)
    if json_path:
        write_json_atomic(json_path, summary)


def _object_sizes(c_dir, cc, summary: dict, labels: dict, step) -> None:
    """Host and (where the toolchain exists) Cortex-M4 object sizes of the exported groups, printed and recorded."""
    from margnet.export import cbuild as xb
    from margnet.export import csource as xs

    host = xb.object_report(c_dir, cc)
    summary["host_objects"] = host
    for g, label in labels.items():
        if g in host:
            _say(f"host_{label}_text_bytes", host[g]["text"])
            _say(f"host_{label}_rodata_bytes", host[g]["rodata"])
    _say("mutable_globals", len(host["mutable_globals"]))
    step("host objects")
    arm = xb.find_cc("arm-none-eabi-gcc")
    if arm is None:
        console.print("[yellow]arm-none-eabi-gcc not found (Debian: apt-get install gcc-arm-none-eabi): "
                      "Cortex-M4 sizes skipped")
        summary["cortex_m4"] = "skipped: arm-none-eabi-gcc not installed"
    else:
        m4 = xb.object_report(c_dir, arm, xb.PEDANTIC + xb.CORTEX_M4)
        summary["cortex_m4"] = m4
        for g, label in labels.items():
            if g in m4:
                _say(f"m4_{label}_text_bytes", m4[g]["text"])
                _say(f"m4_{label}_rodata_bytes", m4[g]["rodata"])
        _say("m4_double_helpers", len(m4["double_helpers"]))
        if "model" in m4:
            try:
                cost = xb.m4_forward_cost(c_dir, arm)
            except xs.ExportError as e:
                console.print(f"[yellow]Cortex-M4 instruction count skipped: {e}")
            else:
                m4["forward"] = cost
                _say("m4_forward_instructions", cost["instructions"])
                _say("m4_forward_cycles_est", cost["cycles"])
    step("Cortex-M4 objects")
