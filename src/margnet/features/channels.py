"""Channel grammar: network input specs such as ``AccGyrMagGRDeIMUf`` (paper Tables 4-6).

A spec is a concatenation of channel *tokens* in any order, each at most once::

    Acc Gyr Mag            noisy sensors (m/s^2, rad/s, uT), body FLU
    EKFe GRDe VQFe ANGe    Euler angles [roll, pitch, yaw] (rad) of a filter / of the truth
    EKFq GRDq VQFq ANGq    quaternions [w, x, y, z] (w >= 0) of a filter / of the truth
    EKFa GRDa VQFa         external acceleration of a filter, world ENU (eq. 7, m/s^2)
    EKF6e GRD6e VQF6e      the same three of the magnetometer-free 6-axis filters (EKF6, GRD6,
    EKF6q GRD6q VQF6q      VQF6): no magnetic heading, their yaw is set by an initial heading
    EKF6a GRD6a VQF6a      (:func:`margnet.features.compute.align_heading`; the truth's where there is one)
    IMUf                   the four features of Table 5 (:mod:`margnet.features.imuf`)
    Baro                   barometric altitude (m), where the record has a barometer

``ANG`` is the ground-truth orientation (the paper's reference networks).
Tokens are case-sensitive and prefix-free, so a spec has exactly one parse.

Dropping columns (Appendix B channel-skip test): a spec may end with one or more
``-COLUMN`` suffixes naming columns to leave out, e.g. ``AccGyrMagGRDeIMUf-MX`` has
15 columns. :func:`skip` builds such a spec from a column index or name, and
:func:`skip_variants` lists all of them, so a skipped network is described by one
string (stored in model files and accepted by ``Dataset.arrays``).
"""

from __future__ import annotations

from margnet.core.errors import ConfigError

#: token -> its column names, in storage order (the order of the dataset's columns).
TOKENS: dict[str, tuple[str, ...]] = {
    "Acc": ("AX", "AY", "AZ"),
    "Gyr": ("GX", "GY", "GZ"),
    "Mag": ("MX", "MY", "MZ"),
    "EKFe": ("EkfX", "EkfY", "EkfZ"),
    "EKFq": ("EkfQW", "EkfQX", "EkfQY", "EkfQZ"),
    "GRDe": ("GrdX", "GrdY", "GrdZ"),
    "GRDq": ("GrdQW", "GrdQX", "GrdQY", "GrdQZ"),
    "EKFa": ("EkfAX", "EkfAY", "EkfAZ"),
    "GRDa": ("GrdAX", "GrdAY", "GrdAZ"),
    "ANGe": ("AngX", "AngY", "AngZ"),
    "ANGq": ("AngQW", "AngQX", "AngQY", "AngQZ"),
    "IMUf": ("ACCmag", "GYRmag", "ACCma20", "ACCdma20"),
    "VQFe": ("VqfX", "VqfY", "VqfZ"),
    "VQFq": ("VqfQW", "VqfQX", "VqfQY", "VqfQZ"),
    "VQFa": ("VqfAX", "VqfAY", "VqfAZ"),
    "Baro": ("BaroZ",),
    # magnetometer-free (6-axis) filters; after the paper's tokens, so stored layouts keep their order
    "EKF6e": ("Ekf6X", "Ekf6Y", "Ekf6Z"),
    "EKF6q": ("Ekf6QW", "Ekf6QX", "Ekf6QY", "Ekf6QZ"),
    "EKF6a": ("Ekf6AX", "Ekf6AY", "Ekf6AZ"),
    "GRD6e": ("Grd6X", "Grd6Y", "Grd6Z"),
    "GRD6q": ("Grd6QW", "Grd6QX", "Grd6QY", "Grd6QZ"),
    "GRD6a": ("Grd6AX", "Grd6AY", "Grd6AZ"),
    "VQF6e": ("Vqf6X", "Vqf6Y", "Vqf6Z"),
    "VQF6q": ("Vqf6QW", "Vqf6QX", "Vqf6QY", "Vqf6QZ"),
    "VQF6a": ("Vqf6AX", "Vqf6AY", "Vqf6AZ"),
}

#: Tokens of the 6-axis (magnetometer-free) filters.
SIX_AXIS: tuple[str, ...] = tuple(t for t in TOKENS if t[:4] in ("EKF6", "GRD6", "VQF6"))
#: Tokens every dataset file lists in its ``columns`` attribute (the paper's; 6-axis ones only where stored).
LEGACY: tuple[str, ...] = tuple(t for t in TOKENS if t not in SIX_AXIS)

#: Units of each token's columns (SI, as stored; see docs/dataset.md for GYRmag).
UNITS: dict[str, str] = {
    "Acc": "m/s2", "Gyr": "rad/s", "Mag": "uT",
    "EKFe": "rad", "GRDe": "rad", "VQFe": "rad", "ANGe": "rad",
    "EKFq": "1", "GRDq": "1", "VQFq": "1", "ANGq": "1",
    "EKFa": "m/s2", "GRDa": "m/s2", "VQFa": "m/s2",
    "IMUf": "m/s2,rad/s,m/s2,m/s3",
    "Baro": "m",
    **{t: ("rad" if t.endswith("e") else "1" if t.endswith("q") else "m/s2") for t in SIX_AXIS},
}

#: Column name -> (token, component index); every column name is unique across tokens.
COLUMN_INDEX: dict[str, tuple[str, int]] = {
    c: (tok, i) for tok, cols in TOKENS.items() for i, c in enumerate(cols)
}
assert len(COLUMN_INDEX) == sum(len(c) for c in TOKENS.values()), "column names must be unique"

_VALID = " ".join(TOKENS)


def filter_of(token: str) -> str | None:
    """The orientation filter behind a channel token: ``"GRDa" -> "GRD"``, ``"VQF6q" -> "VQF6"``; else None."""
    if token[:-1] in ("EKF", "GRD", "VQF", "EKF6", "GRD6", "VQF6") and token[-1] in "eqa":
        return token[:-1]
    return None


def needs_mag(token: str) -> bool:
    """True for the tokens that need a magnetometer: ``Mag`` and the 9-axis filters' channels."""
    f = filter_of(token)
    return token == "Mag" or (f is not None and not f.endswith("6"))


def quat_token(token: str) -> str:
    """The quaternion token of a filter channel: ``"GRD6a" -> "GRD6q"`` (what bias handling rotates with)."""
    f = filter_of(token)
    if f is None:
        raise ConfigError(f"{token!r} is not a filter channel (EKFa, GRD6a, ...)")
    return f + "q"


def columns_attr(tokens) -> dict[str, list[str]]:
    """The ``columns`` attribute of a dataset file holding ``tokens``: the paper's tokens, plus the
    6-axis ones it stores (so a file without them keeps its bytes)."""
    have = set(tokens)
    return {t: list(c) for t, c in TOKENS.items() if t in LEGACY or t in have}


class ChannelError(ConfigError):
    """A channel spec that does not parse (unknown / repeated token, empty, bad skip)."""


def _split(spec: str) -> tuple[list[str], list[str]]:
    """Tokens and dropped column names of ``spec`` (validated)."""
    if not isinstance(spec, str):
        raise ChannelError(f"channel spec must be a string, got {type(spec).__name__}")
    body, *drops = spec.strip().split("-")
    if not body:
        raise ChannelError(f"empty channel spec {spec!r}; concatenate tokens from: {_VALID}")
    tokens: list[str] = []
    pos = 0
    while pos < len(body):
        # the token set is prefix-free, so the first match is the only one
        tok = next((t for t in TOKENS if body.startswith(t, pos)), None)
        if tok is None:
            raise ChannelError(
                f"unknown channel token at {body[pos:]!r} in spec {spec!r}; valid tokens: {_VALID}"
            )
        if tok in tokens:
            raise ChannelError(f"channel token {tok!r} repeated in spec {spec!r}; valid tokens: {_VALID}")
        tokens.append(tok)
        pos += len(tok)
    present = [c for t in tokens for c in TOKENS[t]]
    seen: set[str] = set()
    for d in drops:
        if d not in present:
            raise ChannelError(
                f"cannot skip column {d!r} in spec {spec!r}: not one of its columns ({' '.join(present)})"
            )
        if d in seen:
            raise ChannelError(f"column {d!r} skipped twice in spec {spec!r}")
        seen.add(d)
    if len(seen) == len(present):
        raise ChannelError(f"spec {spec!r} skips every column")
    return tokens, list(drops)


def parse(spec: str) -> list[str]:
    """Tokens of ``spec`` in the order written, e.g. ``"AccEKFq"`` -> ``["Acc", "EKFq"]``.

    Raises
    ------
    ChannelError
        Empty spec, unknown or repeated token, or a bad ``-COLUMN`` skip; the
        message lists the valid tokens.
    """
    return _split(spec)[0]


def skipped(spec: str) -> list[str]:
    """Column names dropped by ``-COLUMN`` suffixes of ``spec`` (empty list if none)."""
    return _split(spec)[1]


def columns(spec: str) -> list[str]:
    """Column names of ``spec`` in input order (token order, then component order)."""
    tokens, drops = _split(spec)
    return [c for t in tokens for c in TOKENS[t] if c not in drops]


def dim(spec: str) -> int:
    """Input dimension (number of columns) of ``spec``."""
    return len(columns(spec))


def canonical(spec: str) -> str:
    """``spec`` validated and re-written with its skips in column order (stable string)."""
    tokens, drops = _split(spec)
    body = "".join(tokens)
    order = [c for t in tokens for c in TOKENS[t] if c in drops]
    return body + "".join(f"-{c}" for c in order)


def selection(spec: str) -> list[tuple[str, list[int]]]:
    """For each token of ``spec``: ``(token, kept component indices)``; how datasets slice their arrays."""
    tokens, drops = _split(spec)
    out = []
    for t in tokens:
        keep = [i for i, c in enumerate(TOKENS[t]) if c not in drops]
        if keep:
            out.append((t, keep))
    return out


def skip(spec: str, column: int | str) -> str:
    """Spec with one more column left out (Appendix B), by index into ``columns(spec)`` or by name.

    Examples
    --------
    >>> skip("AccGyr", 0)
    'AccGyr-AX'
    >>> dim(skip("AccGyrMagGRDeIMUf", "MX"))
    15
    """
    cols = columns(spec)
    if isinstance(column, str):
        if column not in cols:
            raise ChannelError(f"cannot skip column {column!r}: not in spec {spec!r} ({' '.join(cols)})")
        name = column
    else:
        k = int(column)
        if not 0 <= k < len(cols):
            raise ChannelError(f"column index {k} out of range for spec {spec!r} ({len(cols)} columns)")
        name = cols[k]
    return canonical(f"{spec}-{name}")


def skip_variants(spec: str) -> list[tuple[str, str]]:
    """``(column, spec without that column)`` for every column of ``spec`` (Appendix B sweep)."""
    return [(c, skip(spec, c)) for c in columns(spec)]
