"""HDF5 helpers: deterministic (byte-identical for the same content) and atomic files."""

from __future__ import annotations

import contextlib
import json
from collections.abc import Iterator
from pathlib import Path

import h5py
import numpy as np

from margnet.core.errors import DataError
from margnet.core.provenance import OutputError, atomic_path, os_reason


@contextlib.contextmanager
def h5_create(path: str | Path) -> Iterator[h5py.File]:
    """Open a new HDF5 file under a temporary name; renamed onto ``path`` on success.

    A file that cannot be created, written or closed (read-only place, disk full) raises
    :class:`~margnet.core.provenance.OutputError` naming ``path``; the temporary file is removed.
    """
    with atomic_path(path) as tmp:
        try:
            f = h5py.File(tmp, "w", libver=("earliest", "v110"))
        except OSError as e:
            raise OutputError(f"cannot create the HDF5 file ({_h5_reason(e)})", path) from None
        ok = False
        try:
            yield f
            ok = True
        except OSError as e:
            if tmp.name in str(e):  # HDF5's write failures name the file they write
                raise OutputError(f"cannot write the HDF5 file ({_h5_reason(e)})", path) from None
            raise
        finally:
            try:
                f.close()
            except OSError as e:
                if ok:  # the body's own exception, if any, is the one to report
                    raise OutputError(f"cannot write the HDF5 file ({_h5_reason(e)})", path) from None


def _h5_reason(e: OSError) -> str:
    if e.errno is not None:
        return os_reason(e)
    text = str(e)
    for key, reason in (("No space", "no space left on device"), ("Read-only", "read-only file system"),
                        ("ermission denied", "permission denied")):
        if key in text:
            return reason
    return text.split(";")[0].strip() or type(e).__name__


def put(group: h5py.Group, name: str, data, unit: str | None = None, **attrs) -> h5py.Dataset:
    """Create a dataset without timestamps (so equal content gives equal bytes)."""
    ds = group.create_dataset(name, data=np.asarray(data), track_times=False)
    if unit is not None:
        ds.attrs["unit"] = unit
    for k, v in attrs.items():
        ds.attrs[k] = v
    return ds


def put_json_attr(obj: h5py.HLObject, name: str, value) -> None:
    """Store ``value`` as a canonical JSON string attribute."""
    obj.attrs[name] = json.dumps(value, sort_keys=True, default=str)


def get_json_attr(obj: h5py.HLObject, name: str, default=None):
    """Read a JSON attribute written by :func:`put_json_attr`."""
    if name not in obj.attrs:
        return default
    v = obj.attrs[name]
    if isinstance(v, bytes):
        v = v.decode()
    return json.loads(v)


def h5_open(path: str | Path, kind: str = "HDF5 file") -> h5py.File:
    """Open an HDF5 file for reading, turning OS/format errors into one-line DataErrors."""
    p = Path(path)
    if not p.exists():
        raise DataError(f"{kind} not found", p)
    try:
        return h5py.File(p, "r")
    except OSError as e:
        raise DataError(f"not a readable HDF5 file ({str(e).split(';')[0]})", p) from None


def require(group: h5py.Group, name: str, path: str | Path) -> h5py.Dataset:
    """Return ``group[name]`` or raise a DataError naming the missing dataset."""
    if name not in group:
        raise DataError(f"missing dataset '{group.name.rstrip('/')}/{name}'", path)
    return group[name]


def read_float64(f: h5py.Group, found: list[str]) -> np.ndarray | None:
    """The datasets ``found`` read straight into one float64 array (HDF5 converts), or None.

    One dataset -> its shape; several equal-length 1-D ones -> their ``(N, k)`` column stack. Only
    for float32/64 and integers of up to 32 bits (exact in float64, so the values are those of
    ``np.asarray(ds[()], dtype=float)``); None for anything else (the caller's general path).
    """
    ds = [f[d] for d in found]
    if not all(isinstance(d, h5py.Dataset) for d in ds):
        return None
    ok = all((d.dtype.kind == "f" and d.dtype.itemsize in (4, 8)) or (d.dtype.kind in "iu" and d.dtype.itemsize <= 4)
             for d in ds)
    shapes = {d.shape for d in ds}
    if not ok or len(shapes) != 1 or not ds[0].shape or ds[0].size == 0:
        return None
    if len(ds) == 1:
        out = np.empty(ds[0].shape, dtype=float)
        ds[0].read_direct(out)
        return out
    if len(ds[0].shape) != 1:
        return None
    out = np.empty((ds[0].shape[0], len(ds)), dtype=float)
    for j, d in enumerate(ds):
        d.read_direct(out, dest_sel=np.s_[:, j])
    return out
