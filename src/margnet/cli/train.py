"""``margnet train``, ``margnet predict`` and ``margnet info`` (networks, paper §2.7-2.9)."""

from __future__ import annotations

import click

from margnet.cli.common import OutputFile, console, json_option, progress

SPLITS = ("train", "validation", "test")


def _fmt_r(r: dict) -> str:
    return "  ".join(f"{k} {r[k]:.4f}" for k in ("X", "Y", "Z", "A"))


PAPER_ONLY = ("--trainer", "--init", "--no-scaling", "--device", "--max-time")
#: ``--init`` values that name an initialisation scheme of a paper network; any other value is a model file.
INIT_SCHEMES = ("nguyen-widrow", "glorot")


@click.command("train")
@click.argument("dataset_paths", metavar="DATASET...", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("--arch", type=click.Choice(["cfnn1", "cfnn2", "ftdnn"]), default=None,
              help="A paper network: cascade-forward with 1 / 2 hidden layers, or focused time-delay "
                   "(default cfnn2 when --inputs or --hidden is given).")
@click.option("--hidden", type=int, default=None, help="Paper network: neurons per hidden layer (default 34).")
@click.option("--inputs", "spec", default=None,
              help="Paper network: channel spec of the inputs (default AccGyrMagGRDeIMUf; see `margnet channels`).")
@click.option("--trainer", type=click.Choice(["fast", "lm"]), default=None,
              help="Paper network: fast = Adam + early stopping (default); lm = Levenberg-Marquardt as MATLAB trainlm.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the weights and batch order.")
@click.option("--repeats", type=click.IntRange(min=1), default=None,
              help="Train seeds seed, seed+1, ...; keep the best on validation (default: 3 for the default "
                   "estimator, 1 for a paper network, which then reports mean +- sd).")
@click.option("--max-epochs", type=click.IntRange(min=1), default=None,
              help="Epoch limit of the trainer (the default estimator: its fixed number of epochs, 40).")
@click.option("--max-time", "max_time", type=float, default=None, help="Paper network: time limit per network, s.")
@click.option("--init", "init", default=None, metavar="MODEL|SCHEME",
              help="A trained model file to fine-tune (continue training from; either kind, its inputs kept), "
                   "or for a new paper network the initial weights: nguyen-widrow (default, MATLAB initnw) "
                   "or glorot.")
@click.option("--no-mag", "no_mag", is_flag=True,
              help="Default estimator without any magnetometer input: 6-axis bases only (EKF6a, GRD6a, VQF6a); "
                   "the dataset needs those channels.")
@click.option("--no-baro", "no_baro", is_flag=True,
              help="Default estimator: do not read the barometer even where the dataset has one (a model for "
                   "vehicles that log none).")
@click.option("--validation", "validation_path", type=click.Path(dir_okay=False), default=None, metavar="DATASET",
              help="Select the model on this dataset's validation split and score its splits, instead of the first "
                   "DATASET's; then every DATASET's train split trains (e.g. the simulator's data, selected on the "
                   "target vehicle's real flights).")
@click.option("--no-scaling", is_flag=True, help="Paper network: switch off mapminmax / removeconstantrows.")
@click.option("--device", type=click.Choice(["auto", "cpu", "cuda"]), default=None,
              help="Paper network: torch device (default: LM auto, fast cpu).")
@click.option("--config", "config_path", type=click.Path(dir_okay=False), default=None,
              help="TOML/JSON settings: a TrainConfig for a paper network (top-level keys plus [lm] / [fast]), "
                   "else a HybridConfig (margnet.nn.hybrid; [bias] / [baro] tables); flags override it.")
@click.option("--out", "out", type=OutputFile(keep=True), required=True, help="Model file (.safetensors).")
@json_option
@click.option("--quiet", is_flag=True, help="No progress bar.")
def train(dataset_paths, arch, hidden, spec, trainer, seed, repeats, max_epochs, max_time, init, no_mag, no_baro,
          validation_path, no_scaling, device, config_path, out, json_path, quiet):
    """Train the default estimator, or with --arch/--inputs/--hidden a paper network, and write --out.

    Without --arch, --inputs and --hidden: the default estimator (docs/nn.md): a filter's
    acceleration (the base: chosen among the dataset's filters by validation, 6-axis only with
    --no-mag) with causal bias handling and a per-axis linear causal correction (plus a small
    CFNN2 only where it passes a validation gate), Z fused with the barometer where the dataset
    has one, selected by validation position error over --repeats seeds (default 3); per-axis
    fallback to the bias-handled filter. Prints r and position error per split; --json writes
    ``{"estimator": "hybrid", "r", "pos_err_m", "parameters", "flops_per_sample", "fallback",
    "axes", "seeds", "wall_s", ...}``.

    A paper network prints r (X, Y, Z, A) per split, the parameter count and FLOPs; with --json
    also writes ``{"r": {split: {X, Y, Z, A}}, "parameters", "flops_per_sample", "wall_s",
    "epochs", "stopped"}`` (with --repeats N: "r" is the mean, plus "r_sd", "seeds", "runs").

    --init MODEL fine-tunes: training continues from MODEL (the default estimator: its base,
    linear weights, CFNN and settings; a paper network: its weights, scaling, architecture and
    inputs). Several DATASETs mix data: every DATASET's train split is trained on, the FIRST
    one's validation split selects the model and its splits are scored (e.g. real flights first,
    then the simulator's dataset); --validation DATASET selects and scores on another one.
    """
    import math
    from pathlib import Path

    from margnet.core.errors import ConfigError

    if max_time is not None and not (math.isfinite(max_time) and max_time > 0):
        raise ConfigError(f"--max-time: must be a positive, finite number of seconds, got {max_time:g}")
    scheme, model = None, None
    if init is not None:
        if init in INIT_SCHEMES:
            scheme = init
        elif Path(init).is_file():
            from margnet.nn import Estimator

            model = Estimator.load(init)
        else:
            raise ConfigError(f"--init: {init!r} is neither a model file nor a weight initialisation "
                              f"({', '.join(INIT_SCHEMES)})")
    paper = arch is not None or spec is not None or hidden is not None
    if model is not None and model.kind == "hybrid" and paper:
        raise ConfigError(f"--init {init}: the default estimator; --arch / --inputs / --hidden apply to the "
                          "paper's networks")
    if model is not None and model.kind != "hybrid":
        paper = True
    if not paper:
        given = [name for name, v in zip(PAPER_ONLY, (trainer, scheme, no_scaling or None, device, max_time),
                                         strict=True) if v is not None]
        if given:
            raise ConfigError(f"{given[0]} applies to the paper's networks: add --arch, --inputs or --hidden "
                              "(without them margnet train fits the default estimator)")
        _train_default(list(dataset_paths), seed, repeats or 3, max_epochs, config_path, out, json_path, quiet,
                       no_mag=no_mag, no_baro=no_baro, init=model, validation=validation_path)
        return
    if no_baro:
        raise ConfigError("--no-baro applies to the default estimator; a paper network reads Baro only when "
                          "--inputs names it")
    if model is not None:
        for flag, given, own in (("--arch", arch, model.arch.name), ("--hidden", hidden, model.arch.hidden[0]),
                                 ("--inputs", spec, model.spec)):
            if given is not None and given != own:
                raise ConfigError(f"{flag} {given}: --init {init} keeps its {flag[2:]} ({own})")
        if scheme is None and no_scaling:
            raise ConfigError(f"--no-scaling: --init {init} keeps the model's scaling")
        spec = model.spec
    if no_mag:
        from margnet.features import channels as ch

        if spec is None:
            raise ConfigError("--no-mag with a paper network needs --inputs naming magnetometer-free channels "
                              "(e.g. AccGyrVQF6aIMUf)")
        bad = [t for t in ch.parse(spec) if ch.needs_mag(t)]
        if bad:
            raise ConfigError(f"--no-mag: the inputs {spec} read {bad[0]}, a magnetometer channel (use the 6-axis "
                              "EKF6*, GRD6*, VQF6* tokens)")
    _train_network(list(dataset_paths), arch, hidden, spec or "AccGyrMagGRDeIMUf", trainer, seed, repeats or 1,
                   max_epochs, max_time, scheme, no_scaling, device, config_path, out, json_path, quiet, model,
                   validation_path)


def _train_default(dataset_paths, seed, repeats, max_epochs, config_path, out, json_path, quiet, *, no_mag=False,
                   no_baro=False, init=None, validation=None):
    import dataclasses

    from margnet.core.config import load_config
    from margnet.core.provenance import write_json_atomic
    from margnet.nn.hybrid import HybridConfig
    from margnet.real.default import train_default

    cfg = load_config(HybridConfig, config_path) if config_path else HybridConfig()
    changes = {}
    if max_epochs is not None:
        changes["epochs"] = max_epochs
    if no_mag:
        changes["no_mag"] = True
    if no_baro:
        changes["use_baro"] = False
    if changes:
        cfg = dataclasses.replace(cfg, **changes)
    seeds = list(range(seed, seed + repeats))
    with progress(disable=quiet) as bar:
        tasks = {s: bar.add_task(f"default estimator seed {s}", total=cfg.epochs, info="") for s in seeds}

        def step(rec):
            bar.update(tasks[rec["seed"]], completed=rec["epoch"], info=f"loss {rec['loss']:.4g}")

        res = train_default(dataset_paths[0], cfg, seeds, callback=step, init=init, mix=dataset_paths[1:],
                            validation=validation)
    est = res.model
    est.save(out)
    for split in SPLITS:
        click.echo(f"r {split:<10} {_fmt_r(res.r[split])}")
    for split in SPLITS:
        pe = res.pos_err_m[split]
        click.echo(f"pos_err_m {split:<10} " + "  ".join(f"{h} s {'/'.join(f'{v:.2f}' for v in pe[h])}" for h in pe))
    sel = res.fit.selection.get("base")
    if sel is not None and sel["mode"] == "auto":
        click.echo(f"base {sel['chosen']} (auto, ridge-start validation score: "
                   + ", ".join(f"{b} {c['score']:.3f}" for b, c in sel["candidates"].items()) + ")")
    elif init is not None:
        sel = res.fit.selection
        click.echo(f"init {init.path}: base {est.plan.base}; start per axis "
                   + ", ".join(f"{ax} {w} ({sel['init'][j]:.3f} model / {sel['ridge'][j]:.3f} ridge)"
                               for j, (ax, w) in enumerate(zip("XYZ", sel["start"], strict=True))))
    for run in res.runs:
        click.echo(f"seed {run['seed']}: validation score {run['score']:.3f} (per axis "
                   f"{' '.join(f'{v:.3f}' for v in run['axis_scores'])}), gain {run['gain']:g}, "
                   f"best epoch {run['best_epoch']}, {run['wall_s']:.1f} s")
    click.echo("axes " + "  ".join(f"{ax} {v}" for ax, v in est.axes.items()) + f"; z {est.z}; gain {est.gain:g}; "
               f"fallback {'yes' if est.fallback else 'no'}")
    click.echo(f"wrote {out}: {est.label} on {est.spec}, seeds {res.seeds} (selected {res.fit.best.seed}), "
               f"{res.wall_s:.1f} s; flops_per_sample {est.flops}; parameters {est.n_params}")
    if json_path:
        write_json_atomic(json_path, res.summary())


def _train_network(dataset_paths, arch, hidden, spec, trainer, seed, repeats, max_epochs, max_time, init, no_scaling,
                   device, config_path, out, json_path, quiet, model=None, validation_path=None):
    from pathlib import Path

    from margnet.core.config import load_config
    from margnet.core.errors import DataError
    from margnet.core.provenance import write_json_atomic
    from margnet.dataset import Dataset
    from margnet.features import channels as ch
    from margnet.nn import TrainConfig, configure, train_repeats
    from margnet.nn.training import stack_tables

    cfg = load_config(TrainConfig, config_path) if config_path else TrainConfig()
    changes = {k: v for k, v in (("arch", arch), ("hidden", hidden), ("trainer", trainer), ("init", init),
                                 ("device", device), ("epochs", max_epochs), ("max_time_s", max_time))
               if v is not None}
    if no_scaling:
        changes.update(scaling=False, remove_constant=False)
    if model is not None:
        changes.update(arch=model.arch.name, hidden=int(model.arch.hidden[0]))
    cfg = configure(cfg, **changes)
    ch.columns(spec)  # a bad spec fails before the dataset is read
    sets = [Dataset.open(p) for p in dataset_paths]
    sel = sets[0] if validation_path is None else Dataset.open(validation_path)
    if model is not None:
        for d in [*sets, sel]:
            missing = [t for t in ch.parse(spec) if t not in d.tokens]
            if missing:
                raise DataError(f"--init: the model reads {spec}, the dataset lacks channel {missing[0]!r} "
                                f"(has {' '.join(d.tokens)})", d.path)
    data = {s: sel.table(spec, s) for s in ("validation", "test")}
    parts = [d.table(spec, "train") for d in sets]
    for d, t in [(sel, data["validation"]), *zip(sets, parts, strict=True)]:  # test is only scored: may be empty
        if t.X.shape[0] == 0:
            raise DataError(f"split {t.split!r} holds no samples", d.path)
    if len(parts) > 1 or validation_path is not None:
        prefixes = [("" if i == 0 and validation_path is None else Path(d.path).name + ":")
                    for i, d in enumerate(sets)]
        data["train"] = stack_tables(parts, prefixes, source=sel.provenance())
    else:
        data["train"] = parts[0]
    limit = getattr(cfg, cfg.trainer).epochs
    with progress(disable=quiet) as bar:

        def make_callback(s):
            task = bar.add_task(f"{cfg.arch.upper()}H{cfg.hidden} {cfg.trainer} seed {s}", total=limit, info="")

            def step(rec):
                info = f"train MSE {rec['perf']:.4g}  val MSE {rec['vperf']:.4g}"
                if "val_r" in rec:
                    info += f"  val r {rec['val_r']:.4f}"
                bar.update(task, completed=rec["epoch"], info=info)

            return step

        def on_run(run):
            console.print(f"seed {run.seed}: test r(A) {run.r['test']['A']:.4f}, {run.epochs} epochs ({run.stopped}), "
                          f"{run.wall_s:.1f} s")

        runs = train_repeats(data["train"], data["validation"], cfg, test=data["test"], seed=seed, repeats=repeats,
                             make_callback=make_callback, on_run=on_run, init=model)
    if len(sets) > 1 or validation_path is not None:
        mixed = [d.provenance().to_meta() for d in (sets if validation_path is not None else sets[1:])]
        for run in runs.runs:
            run.model.meta["training"]["mix"] = mixed
    est, chosen = runs.model, runs.best
    est.save(out)
    mean, sd = runs.mean, runs.sd
    for split in SPLITS:
        if repeats == 1:
            click.echo(f"r {split:<10} {_fmt_r(chosen.r[split])}")
        else:
            click.echo(f"r {split:<10} " + "  ".join(
                f"{ax} {mean[split][ax]:.4f}+-{sd[split][ax]:.4f}" for ax in ("X", "Y", "Z", "A")))
    click.echo(f"wrote {out}: {est.arch.label} on {spec}, {chosen.epochs} epochs ({chosen.stopped}), "
               f"{chosen.wall_s:.1f} s; flops_per_sample {est.flops}; parameters {est.n_params}")
    if json_path:
        write_json_atomic(json_path, runs.summary())


@click.command("predict")
@click.argument("model_path", metavar="MODEL", type=click.Path(dir_okay=False))
@click.argument("dataset_path", metavar="DATASET", type=click.Path(dir_okay=False))
@click.option("--split", type=click.Choice([*SPLITS, "all"]), default="test", show_default=True)
@click.option("--out", "out", type=OutputFile(), default=None,
              help="Also write predictions, targets and scenario ids (HDF5).")
@json_option
def predict(model_path, dataset_path, split, out, json_path):
    """Run MODEL on a split of DATASET; prints Pearson r per axis (X, Y, Z, A)."""
    import numpy as np

    from margnet.core.errors import ModelFileError
    from margnet.core.provenance import code_version, write_json_atomic
    from margnet.dataset import Dataset, file_sha256
    from margnet.features import channels as ch
    from margnet.io.h5 import h5_create, put, put_json_attr
    from margnet.metrics.correlation import r_xyza
    from margnet.nn import Estimator

    est = Estimator.load(model_path)
    if not est.spec:
        raise ModelFileError("model records no channel spec, so its dataset columns are unknown", model_path)
    est.check_columns(ch.columns(est.spec), model_path)
    ds = Dataset.open(dataset_path)
    X, Y, seg = ds.arrays(est.spec, split)
    pred = est.predict(X, seg)
    r = r_xyza(Y, pred, f"{split} split")
    click.echo(f"r {split} {_fmt_r(r)}")
    if out:
        names = ds.split_names(split)
        with h5_create(out) as f:
            f.attrs["format"] = "margnet-predictions/1"
            f.attrs["model"] = str(model_path)
            f.attrs["model_sha256"] = file_sha256(model_path)
            f.attrs["dataset"] = str(dataset_path)
            f.attrs["split"] = split
            f.attrs["spec"] = est.spec
            f.attrs["code_version"] = code_version()
            put_json_attr(f, "r", r)
            put(f, "pred", pred, unit="m/s2")
            put(f, "target", Y, unit="m/s2")
            put(f, "seg", seg)
            put(f, "scenarios", np.array(names, dtype=object).astype("S"))
        click.echo(f"wrote {out}")
    if json_path:
        write_json_atomic(json_path, {"split": split, "r": r, "samples": int(X.shape[0])})


@click.command("info")
@click.argument("model_path", metavar="MODEL", type=click.Path(dir_okay=False))
@json_option
def info(model_path, json_path):
    """Describe a model file: kind, channel spec, training, metrics, fallback, parameters (last line)."""
    from margnet.core.provenance import write_json_atomic
    from margnet.nn import Estimator

    est = Estimator.load(model_path)
    if est.kind == "hybrid":
        _info_hybrid(model_path, est)
    else:
        _info_network(model_path, est)
    dsi = est.meta.get("dataset") or {}
    if dsi:
        click.echo(f"dataset {dsi.get('path')} sha256 {str(dsi.get('sha256'))[:16]}...")
    rs = (est.meta.get("metrics") or {}).get("r") or {}
    for split in sorted(rs, key=lambda k: (SPLITS.index(k) if k in SPLITS else len(SPLITS), k)):
        click.echo(f"r {split:<10} {_fmt_r(rs[split])}")
    click.echo(f"code {est.meta.get('code_version')}")
    click.echo(f"flops_per_sample {est.flops}")
    click.echo(f"fallback {'yes' if est.fallback else 'no'}")
    click.echo(f"parameters {est.n_params}")
    if json_path:
        write_json_atomic(json_path, est.metadata())


def _info_network(model_path, est) -> None:
    a = est.arch
    click.echo(f"{model_path}: {a.label} ({a.name}, hidden {list(a.hidden)}, "
               f"{'cascade' if a.cascade else 'feed-forward'}, input delays {list(a.delays)})")
    click.echo("estimator paper-network")
    cols = est.columns or []
    click.echo(f"inputs {est.spec} ({est.n_in} channels: {' '.join(cols)}); "
               f"kept {est.in_scale.n_kept} -> {est.net.n_in} network inputs")
    method = "mapminmax [-1, 1] + removeconstantrows" if est.in_scale.enabled else "none"
    click.echo(f"scaling {method}; outputs X Y Z (m/s2, world ENU)")
    tr = est.meta.get("training") or {}
    if tr:
        click.echo(f"training {tr.get('trainer')} seed {tr.get('seed')}: {tr.get('epochs')} epochs, "
                   f"stopped: {tr.get('stopped')} (best epoch {tr.get('best_epoch')})")


def _info_hybrid(model_path, est) -> None:
    click.echo(f"{model_path}: {est.label}")
    click.echo("estimator hybrid")
    click.echo(f"inputs {est.spec} ({est.n_in} channels: {' '.join(est.columns)}) at {est.rate_hz:g} Hz; "
               f"outputs X Y Z (m/s2, world ENU)")
    click.echo("axes " + "  ".join(f"{ax} {v}" for ax, v in est.axes.items()) + f"; z {est.z}; gain {est.gain:g}")
    click.echo(f"bias {est.bias.mode}/{est.bias.frame}; EMA taus {' '.join(f'{t:g}' for t in est.plan.taus_s)} s")
    tr = est.meta.get("training") or {}
    if tr:
        click.echo(f"training {tr.get('trainer')} seeds {tr.get('seeds')} selected seed {tr.get('seed')}: "
                   f"{tr.get('epochs')} epochs (best epoch {tr.get('best_epoch')})")
