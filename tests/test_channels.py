"""Channel grammar: parsing, dims of every paper row, skips, errors, the `channels` CLI."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from margnet.cli import main
from margnet.core.errors import MargnetError
from margnet.features import channels as ch
from margnet.features.channels import ChannelError

# token -> width (independent of the module's table, so a wrong table fails)
WIDTH = {"Acc": 3, "Gyr": 3, "Mag": 3, "EKFe": 3, "GRDe": 3, "VQFe": 3, "ANGe": 3,
         "EKFq": 4, "GRDq": 4, "VQFq": 4, "ANGq": 4, "EKFa": 3, "GRDa": 3, "VQFa": 3, "IMUf": 4}


def _paper_rows(paper_results):
    rows = []
    for table in ("table4_cfnn1h18", "table6_cfnn2h15"):
        for group, entries in paper_results[table].items():
            if group == "baseline":
                continue  # baseline "dims" are the filters' inputs, not network inputs
            for spec, vals in entries.items():
                rows.append((table, spec, vals["dim"]))
    return rows


def test_dims_of_every_paper_row(paper_results):
    rows = _paper_rows(paper_results)
    assert len(rows) == 20 + 10  # Table 4: 16 applicable + 4 reference; Table 6: 8 applicable + 2 reference
    for table, spec, paper_dim in rows:
        expected = 10 if spec == "AccGyrANGq" else paper_dim  # Table 4 misprints 9 for 3 + 3 + 4
        assert ch.dim(spec) == expected, (table, spec)


def test_best_network_columns_match_paper_text():
    # paper section 3.2: AX AY AZ, GX GY GZ, MX MY MZ, GrdX GrdY GrdZ, ACCmag GYRmag ACCma20 ACCdma20
    assert ch.columns("AccGyrMagGRDeIMUf") == [
        "AX", "AY", "AZ", "GX", "GY", "GZ", "MX", "MY", "MZ", "GrdX", "GrdY", "GrdZ",
        "ACCmag", "GYRmag", "ACCma20", "ACCdma20"]
    assert ch.parse("AccEKFq") == ["Acc", "EKFq"] and ch.dim("AccEKFq") == 7


def test_order_is_as_written():
    assert ch.parse("IMUfAcc") == ["IMUf", "Acc"]
    assert ch.columns("MagAcc")[:3] == ["MX", "MY", "MZ"]


@given(st.permutations(list(WIDTH)), st.integers(1, len(WIDTH)))
def test_roundtrip_any_order(tokens, k):
    toks = tokens[:k]
    spec = "".join(toks)
    assert ch.parse(spec) == toks
    assert ch.dim(spec) == sum(WIDTH[t] for t in toks)
    assert ch.canonical(spec) == spec
    assert len(set(ch.columns(spec))) == ch.dim(spec)


@pytest.mark.parametrize("spec, msg", [
    ("", "empty"),
    ("AccFoo", "unknown channel token at 'Foo'"),
    ("acc", "unknown channel token"),
    ("AccGyrAcc", "'Acc' repeated"),
    ("AccGyr-MX", "cannot skip column 'MX'"),
    ("Acc-AX-AX", "skipped twice"),
    ("Acc-AX-AY-AZ", "skips every column"),
])
def test_errors_are_one_line_and_list_tokens(spec, msg):
    with pytest.raises(ChannelError, match=msg) as ei:
        ch.parse(spec)
    assert isinstance(ei.value, MargnetError)
    assert "\n" not in str(ei.value)
    if "token" in msg or msg == "empty":
        assert all(t in str(ei.value) for t in WIDTH)


def test_skip_helpers():
    spec = "AccGyrMagGRDeIMUf"
    assert ch.skip(spec, 6) == "AccGyrMagGRDeIMUf-MX"
    assert ch.skip(spec, "MX") == ch.skip(spec, 6)
    s2 = ch.skip(ch.skip(spec, "GYRmag"), "AX")
    assert s2 == "AccGyrMagGRDeIMUf-AX-GYRmag"  # canonical: skips in column order
    assert ch.columns(s2) == [c for c in ch.columns(spec) if c not in ("AX", "GYRmag")]
    assert ch.skipped(s2) == ["AX", "GYRmag"]
    variants = ch.skip_variants(spec)
    assert len(variants) == 16 and all(ch.dim(v) == 15 for _, v in variants)
    assert [c for c, _ in variants] == ch.columns(spec)
    # skipping a whole token's columns leaves the token out of the selection
    assert ch.selection("AccGyr-GX-GY-GZ") == [("Acc", [0, 1, 2])]
    assert ch.selection("AccEKFq-EkfQW") == [("Acc", [0, 1, 2]), ("EKFq", [1, 2, 3])]
    with pytest.raises(ChannelError, match="out of range"):
        ch.skip("Acc", 3)
    with pytest.raises(ChannelError, match="not in spec"):
        ch.skip("Acc", "GX")


def test_cli_channels_contract(capsys):
    assert main(["channels", "AccGyrMagGRDeIMUf"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[:-1] == ch.columns("AccGyrMagGRDeIMUf")
    assert lines[-1] == "dim 16"
    assert main(["channels", "AccGyrANGq-AngQW"]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == "dim 9"


def test_cli_channels_bad_spec(capsys):
    assert main(["channels", "AccBogus"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: unknown channel token") and "\n" not in err
