"""``margnet evaluate``: a model and the filter baselines side by side on a dataset split."""

from __future__ import annotations

import click

from margnet.cli.common import json_option


@click.command("evaluate")
@click.argument("dataset_path", metavar="DATASET", type=click.Path(dir_okay=False))
@click.argument("model_path", metavar="MODEL", type=click.Path(dir_okay=False))
@click.option("--split", type=click.Choice(["train", "validation", "test"]), default="test", show_default=True)
@click.option("--windows", "n_windows", type=click.IntRange(min=1), default=100, show_default=True,
              help="Integration windows drawn from the split (the same for every method).")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the window draw.")
@json_option
def evaluate(dataset_path, model_path, split, n_windows, seed, json_path):
    """Per-axis r and median position error after 5, 10, 15 s for MODEL and EKFa, GRDa, VQFa.

    The 6-axis EKF6a, GRD6a, VQF6a rows are added where the dataset has those channels.

    Every method is integrated from the true initial state over the same windows. The
    ``<filter>+bias`` rows are the plain filters with the default estimator's bias handling
    (hover calibration, and barometer fusion for Z where the dataset has a Baro channel), so
    the network's gain is separated from the calibration's. With
    --json writes ``{"split", "windows", "model": ROW, "baselines": {name: ROW}}`` where
    ``ROW = {"r": {"X","Y","Z","A"}, "pos_err_m": {"5": [x,y,z], "10": [...], "15": [...]}}``.

    Example: ``margnet evaluate ds.h5 model.safetensors --split test --json eval.json``
    """
    from margnet.core.errors import ModelFileError
    from margnet.core.provenance import write_json_atomic
    from margnet.dataset import Dataset
    from margnet.features import channels as ch
    from margnet.features.bias import BaroConfig, BiasConfig, correct_channels
    from margnet.metrics.evaluate import FILTER_BASELINES, evaluate_dataset, format_rows
    from margnet.metrics.integration import WindowConfig
    from margnet.nn import Estimator

    est = Estimator.load(model_path)
    if not est.spec:
        raise ModelFileError("model records no channel spec, so its dataset columns are unknown", model_path)
    est.check_columns(ch.columns(est.spec), model_path)
    ds = Dataset.open(dataset_path)
    bias, baro = BiasConfig(), BaroConfig()

    def handled(sc, name, a):
        return correct_channels(sc, name, ds.rate_hz, bias, baro)

    # the 6-axis filters' rows where the dataset has them (magnetometer-free datasets: real flights)
    baselines = (*FILTER_BASELINES, "EKF6a", "GRD6a", "VQF6a")
    ev = evaluate_dataset(ds, est.predict, est.spec, split, WindowConfig(n_windows=n_windows, seed=seed),
                          baselines=baselines, corrected={"+bias": handled})
    for line in format_rows(ev):
        click.echo(line)
    if json_path:
        write_json_atomic(json_path, ev.to_dict())
