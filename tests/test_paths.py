"""Data defaults: MARGNET_DATA / MARGNET_PAPER_RESULTS, else ../shared."""

from __future__ import annotations

from pathlib import Path

from margnet.cli import main
from margnet.core.paths import data_dir, paper_results_path


def test_env_vars_decide(monkeypatch, tmp_path):
    monkeypatch.setenv("MARGNET_DATA", str(tmp_path / "data"))
    monkeypatch.delenv("MARGNET_PAPER_RESULTS", raising=False)
    assert data_dir("broad") == tmp_path / "data" / "broad"
    assert paper_results_path() == tmp_path / "reference" / "paper_results.json"
    monkeypatch.setenv("MARGNET_PAPER_RESULTS", str(tmp_path / "p.json"))
    assert paper_results_path() == tmp_path / "p.json"


def test_without_env_the_shared_folder_beside_the_checkout(monkeypatch, tmp_path):
    monkeypatch.delenv("MARGNET_DATA", raising=False)
    monkeypatch.delenv("MARGNET_PAPER_RESULTS", raising=False)
    monkeypatch.chdir(tmp_path)  # no ../shared here: the checkout's is used where it exists
    repo_shared = Path(__file__).resolve().parents[1].parent / "shared"
    if repo_shared.is_dir():
        assert data_dir() == repo_shared / "data"


def test_commands_honour_margnet_data(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv("MARGNET_DATA", str(tmp_path / "nowhere"))
    assert main(["filters", "broad", "--json", str(tmp_path / "b.json")]) == 2
    assert str(tmp_path / "nowhere" / "broad") in capsys.readouterr().err
    monkeypatch.delenv("MARGNET_PAPER_RESULTS", raising=False)
    assert main(["experiment", "baselines", str(tmp_path / "ds.h5"), "--out", str(tmp_path / "e")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "error:" in err
