"""Report building blocks: tables next to the paper's numbers, and ``results.json``.

``results.json`` (contract of ``margnet reproduce``, issue 6)::

    {"format": "margnet-results/2", "code_version": ..., "config": {...}, "seed": S,
     "tables": {"table4": {"<row>": {"label", "group", "spec", "dim",
                                      "mean": {"X","Y","Z","A"}, "sd": {"X","Y","Z","A"} (null with 1 seed),
                                      "n": seeds, "paper": {"X","Y","Z","A"} or null}, ...},
                "table6": {...}, "rate": {...}, "channels_CFNN2H15": {...}, ...},
     "table7": {"<method>": {"5s": {"mean": [x, y, z], "sd": [...] or null, "n": seeds,
                                     "paper": [x, y, z] or null}, "10s": ..., "15s": ...}},
     "extra": {...},                   # curves and anything else an experiment stores
     "timings": {"wall_s": W, "stages_s": {...}, "tasks": {"<sweep>": {"<task label>":
                 {"wall_s", "fit_s", "train_wall_s", "worker", "cached"}}}}}

Everything that depends on the machine (wall times, worker names, whether a task came
from the cache) is under ``timings`` and nowhere else: two runs of the same
configuration and seed give ``results.json`` documents equal once ``timings`` is
dropped (:func:`comparable`).

Markdown tables put, for every axis, our value (mean +- sd over seeds), the paper's
value and the difference (ours - paper) side by side.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from margnet.core.errors import DataError
from margnet.core.paths import paper_results_path
from margnet.core.provenance import code_version, write_json_atomic, write_text_atomic

RESULTS_FORMAT = "margnet-results/2"
AXES = ("X", "Y", "Z", "A")
#: Paper table key in paper_results.json -> its groups in printing order.
PAPER_TABLES = {
    "table4": ("table4_cfnn1h18", ("baseline", "applicable", "ground_truth_angles")),
    "table6": ("table6_cfnn2h15", ("applicable", "ground_truth_angles")),
}


def default_paper_results_path() -> Path:
    """Where the paper's numbers are when no path is given (:func:`margnet.core.paths.paper_results_path`)."""
    return paper_results_path()


def load_paper_results(path: str | Path | None = None) -> dict:
    """The paper's numbers (``paper_results.json``); DataError when missing or invalid."""
    p = Path(path) if path is not None else default_paper_results_path()
    try:
        doc = json.loads(p.read_text())
    except FileNotFoundError:
        raise DataError("paper results not found (set MARGNET_PAPER_RESULTS or MARGNET_DATA, or run beside "
                        "../shared)", p) from None
    except (OSError, ValueError) as e:
        raise DataError(f"cannot read paper results: {e}", p) from None
    for key in ("table4_cfnn1h18", "table6_cfnn2h15", "table7_position_error_m"):
        if key not in doc:
            raise DataError(f"paper results lack {key!r}", p)
    return doc


def paper_rows(paper: Mapping, table: str) -> list[dict]:
    """Rows of the paper's Table 4 or 6 as ``{"group", "spec", "dim", "r": {X,Y,Z,A}}`` in print order."""
    if table not in PAPER_TABLES:
        raise DataError(f"no paper table {table!r} (valid: {', '.join(PAPER_TABLES)})")
    key, groups = PAPER_TABLES[table]
    rows = []
    for g in groups:
        for spec, v in paper[key].get(g, {}).items():
            rows.append({"group": g, "spec": spec, "dim": v.get("dim"), "r": {ax: float(v[ax]) for ax in AXES}})
    return rows


def _num(v, digits: int) -> str:
    return "–" if v is None or (isinstance(v, float) and math.isnan(v)) else f"{v:.{digits}f}"


def fmt_mean_sd(mean, sd, digits: int = 3) -> str:
    """``"0.812 ± 0.004"``, or ``"0.812"`` when the sd is undefined (one seed)."""
    if mean is None:
        return "–"
    return f"{mean:.{digits}f}" + ("" if sd is None else f" ± {sd:.{digits}f}")


def _diff(ours, paper, digits: int) -> str:
    if ours is None or paper is None:
        return "–"
    return f"{ours - paper:+.{digits}f}"


def r_table_markdown(rows: Sequence[Mapping], digits: int = 3, axes: Sequence[str] = AXES) -> str:
    """Markdown table of r rows: label, dim, then per axis ours (mean ± sd) | paper | Δ.

    Parameters
    ----------
    rows : sequence of mapping
        ``{"label", "dim" (optional), "mean": {ax: r}, "sd": {ax: r or None}, "paper": {ax: r} or None}``;
        ``mean`` may be None for a paper row we did not run.
    """
    head = ["row", "dim"]
    for ax in axes:
        head += [f"r({ax}) ours", "paper", "Δ"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * 2 + "---:|" * (3 * len(axes))]
    for r in rows:
        mean, sd, paper = r.get("mean") or {}, r.get("sd") or {}, r.get("paper") or {}
        cells = [str(r.get("label", "")), "" if r.get("dim") is None else str(r["dim"])]
        for ax in axes:
            cells += [fmt_mean_sd(mean.get(ax), sd.get(ax), digits), _num(paper.get(ax), digits),
                      _diff(mean.get(ax), paper.get(ax), digits)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def table7_markdown(ours: Mapping[str, Mapping[str, Mapping]], paper: Mapping[str, Mapping[str, Sequence]] | None,
                    names: Mapping[str, str] | None = None, digits: int = 2) -> str:
    """Markdown Table 7: per method and horizon, |position error| per axis (m): ours | paper | Δ.

    Parameters
    ----------
    ours : method -> horizon key ("5s") -> {"mean": [x, y, z], "sd": [...] or None}
    paper : paper method -> horizon -> [x, y, z] (``paper_results["table7_position_error_m"]``)
    names : our method -> the paper's method name (e.g. ``{"CFNN2H34 (fast)": "CFNN2H34"}``)
    """
    names = dict(names or {})
    head = ["method", "horizon"]
    for ax in "XYZ":
        head += [f"{ax} ours [m]", "paper", "Δ"]
    lines = ["| " + " | ".join(head) + " |", "|---|---|" + "---:|" * 9]
    for method, per_h in ours.items():
        pm = (paper or {}).get(names.get(method, method), {})
        for h, v in per_h.items():
            mean, sd = v["mean"], v.get("sd")
            pv = pm.get(h) if isinstance(pm, Mapping) else None
            cells = [method, h]
            for i in range(3):
                cells += [fmt_mean_sd(mean[i], None if sd is None else sd[i], digits),
                          _num(None if pv is None else float(pv[i]), digits),
                          _diff(mean[i], None if pv is None else float(pv[i]), digits)]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def ordering_agreement(ours: Mapping[str, float], paper: Mapping[str, float]) -> dict:
    """Rank agreement of two row scorings on their common rows (does the paper's ordering hold?).

    Returns ``{"n", "spearman", "kendall", "best_ours", "best_paper"}``.
    """
    from scipy import stats

    common = [k for k in ours if k in paper and ours[k] is not None]
    if len(common) < 3:
        raise DataError(f"ordering needs at least 3 common rows, got {len(common)}")
    a = np.array([ours[k] for k in common], dtype=float)
    b = np.array([paper[k] for k in common], dtype=float)
    return {
        "n": len(common),
        "spearman": float(stats.spearmanr(a, b).statistic),
        "kendall": float(stats.kendalltau(a, b).statistic),
        "best_ours": common[int(np.argmax(a))],
        "best_paper": common[int(np.argmax(b))],
    }


def _finite_or_none(v, where: str):
    if v is None:
        return None
    f = float(v)
    if not math.isfinite(f):
        raise DataError(f"results: non-finite value at {where}")
    return f


class Results:
    """Collects every table's numbers and writes ``results.json`` (format in the module docstring)."""

    def __init__(self, config: Mapping | None = None, seed: int | None = None):
        self.config = dict(config or {})
        self.seed = seed
        self.tables: dict[str, dict[str, dict]] = {}
        self.table7: dict[str, dict[str, dict]] = {}
        self.extra: dict = {}
        self.timings: dict = {}  # machine-dependent: wall times, workers (results.json "timings")

    def add_r_row(self, table: str, key: str, agg: Mapping, *, label: str | None = None, group: str | None = None,
                  spec: str | None = None, dim: int | None = None, paper: Mapping | None = None, **info) -> dict:
        """Add one row: ``agg`` is :func:`margnet.metrics.correlation.aggregate` output.

        ``paper`` may give only some axes (e.g. ``{"A": 0.878}``); the others print as "–".
        """
        mean = {ax: _finite_or_none(agg["mean"][ax], f"{table}.{key}.mean.{ax}") for ax in AXES}
        sd_in = agg.get("sd") or {}
        sd = {ax: _finite_or_none(sd_in.get(ax), f"{table}.{key}.sd.{ax}") for ax in AXES}
        row = {"label": label or key, "group": group, "spec": spec, "dim": dim, "mean": mean, "sd": sd,
               "n": int(agg.get("n", 1)),
               "paper": None if paper is None else {ax: float(paper[ax]) for ax in AXES if ax in paper},
               **info}
        self.tables.setdefault(table, {})[key] = row
        return row

    def add_table7(self, method: str, horizon: str, agg: Mapping, paper: Sequence[float] | None = None) -> None:
        """Add a Table 7 cell: ``agg`` is :func:`margnet.metrics.correlation.aggregate_vectors` output (m)."""
        mean = [_finite_or_none(v, f"table7.{method}.{horizon}") for v in agg["mean"]]
        sd = None if agg.get("sd") is None else [_finite_or_none(v, f"table7.{method}.{horizon}.sd")
                                                 for v in agg["sd"]]
        if len(mean) != 3:
            raise DataError(f"table7.{method}.{horizon}: expected [x, y, z], got {len(mean)} values")
        self.table7.setdefault(method, {})[horizon] = {
            "mean": mean, "sd": sd, "n": int(agg.get("n", 1)),
            "paper": None if paper is None else [float(v) for v in paper]}

    def rows_for_markdown(self, table: str) -> list[dict]:
        return list(self.tables.get(table, {}).values())

    def to_dict(self, wall_s: float) -> dict:
        return {"format": RESULTS_FORMAT, "code_version": code_version(), "config": self.config, "seed": self.seed,
                "tables": self.tables, "table7": self.table7, "extra": self.extra,
                "timings": {**self.timings, "wall_s": float(wall_s)}}

    def write(self, path: str | Path, wall_s: float) -> Path:
        doc = self.to_dict(wall_s)
        validate_results(doc)
        write_json_atomic(path, doc)
        return Path(path)


def validate_results(doc: Mapping, path: str | Path | None = None) -> None:
    """Check a results document against the contract; DataError naming the first problem."""
    if doc.get("format") != RESULTS_FORMAT:
        raise DataError(f"results: format {doc.get('format')!r}, expected {RESULTS_FORMAT!r}", path)
    if not isinstance((doc.get("timings") or {}).get("wall_s"), (int, float)):
        raise DataError("results: 'timings.wall_s' missing or not a number", path)
    for t, rows in doc.get("tables", {}).items():
        for k, row in rows.items():
            for part in ("mean", "sd"):
                if set(row.get(part) or {}) != set(AXES):
                    raise DataError(f"results: tables.{t}.{k}.{part} must hold X, Y, Z, A", path)
    for m, per_h in doc.get("table7", {}).items():
        for h, cell in per_h.items():
            if len(cell.get("mean") or []) != 3:
                raise DataError(f"results: table7.{m}.{h}.mean must be [x, y, z]", path)


def comparable(doc: Mapping) -> dict:
    """A results document without its machine-dependent ``timings``: what two runs must share byte for byte."""
    return {k: v for k, v in doc.items() if k != "timings"}


def markdown_document(title: str, sections: Sequence[tuple[str, str]], preamble: str = "") -> str:
    """``# title``, an optional preamble, then ``## heading`` + body per section."""
    out = [f"# {title}\n"]
    if preamble:
        out.append(preamble.rstrip() + "\n")
    for heading, body in sections:
        out.append(f"## {heading}\n\n{body.rstrip()}\n")
    return "\n".join(out)


def write_markdown(path: str | Path, text: str) -> Path:
    """Write the report atomically."""
    write_text_atomic(path, text)
    return Path(path)
