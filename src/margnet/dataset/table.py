"""A dataset split as the typed record the network takes: :class:`~margnet.core.records.ChannelTable`.

``Dataset.table(spec, split)`` is :func:`channel_table`; ``Dataset.provenance()`` is
:func:`dataset_source`. The table carries its provenance, so :func:`margnet.nn.fit` records
where its data came from without being told.
"""

from __future__ import annotations

from collections.abc import Sequence

from margnet.core.records import ChannelTable, DatasetSource
from margnet.dataset.file import file_sha256
from margnet.dataset.splits import SPLITS
from margnet.features import channels as ch


def column_units(spec: str) -> list[str]:
    """Unit of each column of ``spec`` (``channels.UNITS`` per token, per column for IMUf)."""
    out = []
    for tok, keep in ch.selection(spec):
        units = ch.UNITS[tok].split(",")
        out += [units[k] if len(units) > 1 else units[0] for k in keep]
    return out


def dataset_source(ds) -> DatasetSource:
    """Provenance of a :class:`~margnet.dataset.Dataset` (its file's SHA-256 is computed once per object)."""
    sha = ds.__dict__.get("_sha256")
    if sha is None:
        sha = ds.__dict__["_sha256"] = file_sha256(ds.path)
    return DatasetSource(path=str(ds.path), sha256=sha, source_db_sha256=ds.attrs.get("source_db_sha256"),
                         rate_hz=ds.rate_hz, config=ds.config, samples={s: ds.n_samples(s) for s in SPLITS})


def channel_table(ds, spec: str, split: str | Sequence[str] = "train") -> ChannelTable:
    """``ds.arrays(spec, split)`` with columns, units, rate, scenario names and provenance."""
    X, Y, seg = ds.arrays(spec, split)
    return ChannelTable(X=X, Y=Y, seg=seg, columns=ch.columns(spec), units=column_units(spec), spec=spec,
                        rate_hz=ds.rate_hz, split=split if isinstance(split, str) else "",
                        scenarios=ds.split_names(split), source=dataset_source(ds))
