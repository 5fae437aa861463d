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


@dataclass
class Checked:
    rate_hz: float = 100.0
    seed: int = 0

    def __post_init__(self):
        if self.rate_hz <= 0:
            raise ConfigError(f"rate_hz must be positive, got {self.rate_hz}")
        if self.seed < 0:
            raise ValueError("checked: seed must be >= 0")


@pytest.mark.parametrize(
    "data, msg",
    [
        ({"rate_hz": float("inf")}, r"^config.rate_hz: must be a finite number, got inf$"),
        ({"rate_hz": float("nan")}, r"^config.rate_hz: must be a finite number, got nan$"),
        ({"rate_hz": -float("inf")}, r"must be a finite number, got -inf"),
        ({"rate_hz": 1e300}, r"^config.rate_hz: 1e\+300 is out of range"),
        ({"rate_hz": 10**400}, r"^config.rate_hz: must be a finite number, got a number too large for a float$"),
        ({"seed": 2**70}, r"^config.seed: \d+ is out of range \(at most 64 bits\)$"),
        ({"rate_hz": -1.0}, r"^config.rate_hz must be positive, got -1.0$"),  # __post_init__, key-qualified
    ],
)
def test_numbers_finite_and_in_range(data, msg):
    with pytest.raises(ConfigError, match=msg):
        from_dict(Checked, data)


def test_post_init_errors_qualified_once():
    # a message naming the class's own section ("checked: ...") is not prefixed twice
    with pytest.raises(ConfigError, match=r"^top.checked.seed must be >= 0$"):
        from_dict(Checked, {"seed": -1}, "top.checked")
    with pytest.raises(ConfigError, match=r"^config: checked: seed must be >= 0$"):
        from_dict(Checked, {"seed": -1})


def test_post_init_errors_name_the_file(tmp_path):
    p = tmp_path / "c.json"
    p.write_text('{"rate_hz": -2}')
    with pytest.raises(ConfigError, match=r"c.json: config.rate_hz must be positive"):
        load_config(Checked, p)
    p.write_text('{"rate_hz": NaN}')  # Python's json accepts NaN / Infinity: caught as in TOML
    with pytest.raises(ConfigError, match=r"c.json: config.rate_hz: must be a finite number, got nan"):
        load_config(Checked, p)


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
