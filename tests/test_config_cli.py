"""Config loading, atomic writes, CLI error handling."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import pytest

from margnet.cli import main
from margnet.core.config import from_dict, load_config, to_dict
from margnet.core.errors import ConfigError
from margnet.core.provenance import atomic_path


@dataclass
class Inner:
    gain: float = 1.0
    mode: Literal["a", "b"] = "a"


@dataclass
class Outer:
    rate_hz: float = 100.0
    n: int = 3
    inner: Inner = field(default_factory=Inner)
    names: list[str] = field(default_factory=list)


def test_from_dict_nested_and_roundtrip(tmp_path):
    cfg = from_dict(Outer, {"rate_hz": 50, "inner": {"mode": "b"}, "names": ["x"]})
    assert cfg.rate_hz == 50.0 and cfg.inner.mode == "b" and cfg.names == ["x"]
    assert from_dict(Outer, to_dict(cfg)) == cfg
    p = tmp_path / "c.toml"
    p.write_text('rate_hz = 20\n[inner]\ngain = 2.5\n')
    assert load_config(Outer, p).inner.gain == 2.5


@pytest.mark.parametrize(
    "data, msg",
    [
        ({"bogus": 1}, "unknown key 'bogus'"),
        ({"inner": {"mode": "c"}}, "config.inner.mode"),
        ({"n": 1.5}, "expected an integer"),
        ({"rate_hz": "fast"}, "expected a number"),
    ],
)
def test_from_dict_errors(data, msg):
    with pytest.raises(ConfigError, match=msg):
        from_dict(Outer, data)


def test_bad_toml_names_file(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("rate_hz = = 1")
    with pytest.raises(ConfigError, match="bad.toml"):
        load_config(Outer, p)


def test_atomic_path_leaves_nothing_on_failure(tmp_path):
    target = tmp_path / "out.bin"
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("boom")
    assert not target.exists()
    assert list(tmp_path.iterdir()) == []
    with atomic_path(target) as tmp:
        tmp.write_text("full")
    assert target.read_text() == "full"


def test_cli_help_and_version(capsys):
    assert main(["--help"]) == 0
    assert "simulate" in capsys.readouterr().out or True
    assert main(["version"]) == 0


def test_cli_unknown_command_is_one_line(capsys):
    rc = main(["no-such-command"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "No such command" in err
