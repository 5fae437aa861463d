"""Report tables next to the paper's numbers; results.json contract."""

from __future__ import annotations

import json

import pytest

from margnet.core.errors import DataError
from margnet.metrics import correlation as metrics
from margnet.paper import report


def test_paper_rows(paper_results):
    rows4 = report.paper_rows(paper_results, "table4")
    assert len(rows4) == 3 + 16 + 4
    assert rows4[0] == {"group": "baseline", "spec": "Acc", "dim": 3, "r": {"X": 0.422, "Y": 0.205, "Z": 0.891,
                                                                              "A": 0.265}}
    rows6 = report.paper_rows(paper_results, "table6")
    assert [r["spec"] for r in rows6 if r["r"]["A"] == 0.878] == ["AccGyrMagGRDeIMUf"]
    with pytest.raises(DataError):
        report.paper_rows(paper_results, "table5")


def test_default_paper_results_path_points_at_shared(paper_results):
    assert report.load_paper_results() == paper_results


def test_load_paper_results_errors(tmp_path):
    with pytest.raises(DataError, match="not found"):
        report.load_paper_results(tmp_path / "none.json")
    (tmp_path / "p.json").write_text('{"table4_cfnn1h18": {}}')
    with pytest.raises(DataError, match="lack"):
        report.load_paper_results(tmp_path / "p.json")


def test_r_table_markdown_side_by_side():
    agg = metrics.aggregate([{"X": 0.80, "Y": 0.70, "Z": 0.95, "A": 0.85}, {"X": 0.82, "Y": 0.72, "Z": 0.95,
                                                                             "A": 0.87}])
    md = report.r_table_markdown([
        {"label": "AccGyrMagGRDe", "dim": 12, **agg, "paper": {"X": 0.779, "Y": 0.728, "Z": 0.945, "A": 0.848}},
        {"label": "paper only", "mean": None, "paper": {"X": 0.5, "Y": 0.5, "Z": 0.5, "A": 0.5}},
    ])
    lines = md.splitlines()
    assert len(lines) == 4 and lines[0].count("|") == 2 + 12 + 1
    cells = [c.strip() for c in lines[2].strip("|").split("|")]
    assert cells[:5] == ["AccGyrMagGRDe", "12", "0.810 ± 0.014", "0.779", "+0.031"]
    assert cells[-3:] == ["0.860 ± 0.014", "0.848", "+0.012"]
    assert "| – | 0.500 | – |" in lines[3]


def test_table7_markdown(paper_results):
    ours = {"CFNN2H34 (fast)": {"5s": {"mean": [1.0, 2.0, 0.5], "sd": [0.1, 0.2, 0.05]}},
            "EKFa": {"10s": {"mean": [10.0, 12.0, 5.0], "sd": None}}}
    md = report.table7_markdown(ours, paper_results["table7_position_error_m"], {"CFNN2H34 (fast)": "CFNN2H34"})
    lines = md.splitlines()
    assert "| CFNN2H34 (fast) | 5s | 1.00 ± 0.10 | 1.51 | -0.51 |" in lines[2]
    assert lines[3].startswith("| EKFa | 10s | 10.00 | 11.22 | -1.22 | 12.00 | 11.78 | +0.22 |")


def test_ordering_agreement():
    paper = {"a": 0.7, "b": 0.8, "c": 0.9, "d": 0.85}
    same = report.ordering_agreement({"a": 0.1, "b": 0.2, "c": 0.4, "d": 0.3}, paper)
    assert same["spearman"] == pytest.approx(1.0) and same["kendall"] == pytest.approx(1.0)
    assert same["best_ours"] == same["best_paper"] == "c"
    rev = report.ordering_agreement({"a": 0.4, "b": 0.3, "c": 0.1, "d": 0.2}, paper)
    assert rev["spearman"] == pytest.approx(-1.0)
    with pytest.raises(DataError, match="at least 3"):
        report.ordering_agreement({"a": 1.0}, paper)


def test_results_json_contract(tmp_path, paper_results):
    res = report.Results(config={"scale": "quick"}, seed=3)
    agg = metrics.aggregate([{"X": 0.4, "Y": 0.2, "Z": 0.9, "A": 0.3}])
    res.add_r_row("table4", "baseline:Acc", agg, label="Acc (raw)", group="baseline", spec="Acc", dim=3,
                  paper=paper_results["table4_cfnn1h18"]["baseline"]["Acc"])
    res.add_table7("EKFa", "5s", metrics.aggregate_vectors([[4.0, 3.0, 1.0], [4.2, 3.2, 1.2]]),
                   paper=paper_results["table7_position_error_m"]["EKFa"]["5s"])
    res.extra["growth"] = {"t_s": [0, 1]}
    p = res.write(tmp_path / "out" / "results.json", wall_s=12.5)
    doc = json.loads(p.read_text())
    assert doc["timings"]["wall_s"] == 12.5 and doc["seed"] == 3 and doc["config"] == {"scale": "quick"}
    # the machine-dependent part is one key: dropping it leaves what two runs must share
    assert "wall_s" not in doc and report.comparable(doc) == {k: v for k, v in doc.items() if k != "timings"}
    with pytest.raises(DataError, match="timings.wall_s"):
        report.validate_results(report.comparable(doc))
    row = doc["tables"]["table4"]["baseline:Acc"]
    assert row["mean"] == {"X": 0.4, "Y": 0.2, "Z": 0.9, "A": 0.3}
    assert row["sd"] == {"X": None, "Y": None, "Z": None, "A": None} and row["paper"]["A"] == 0.265
    cell = doc["table7"]["EKFa"]["5s"]
    assert cell["mean"] == pytest.approx([4.1, 3.1, 1.1]) and cell["n"] == 2 and cell["paper"] == [4.17, 3.75, 1.45]
    report.validate_results(doc)
    bad = dict(doc, tables={"t": {"r": {"mean": {"X": 1}, "sd": {}}}})
    with pytest.raises(DataError, match="must hold X, Y, Z, A"):
        report.validate_results(bad)
    with pytest.raises(DataError, match="non-finite"):
        res.add_r_row("t", "nan", {"mean": {"X": float("nan"), "Y": 0, "Z": 0, "A": 0}, "sd": {}})


def test_markdown_document(tmp_path):
    text = report.markdown_document("Report", [("Table 4", "| a |\n|---|\n| 1 |\n")], preamble="made by tests")
    assert text.startswith("# Report\n") and "## Table 4\n\n| a |" in text
    p = report.write_markdown(tmp_path / "r.md", text)
    assert p.read_text() == text
