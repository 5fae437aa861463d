"""Where the data and the paper's reference numbers are, when a command is not told.

Every data default comes from here, never from a path relative to the installed package:

* ``MARGNET_DATA``: a folder laid out like ``../shared/data`` (``broad/``, ``quadrotor/``,
  ``betaflight/``, ``px4/``); the defaults of ``--data`` options are its sub-folders.
* ``MARGNET_PAPER_RESULTS``: the paper's numbers (``paper_results.json``); without it,
  ``$MARGNET_DATA/../reference/paper_results.json``.
* Neither set: the ``shared`` folder beside the current folder (``../shared`` seen from a
  checkout, the layout the developers and CI use), else the one beside the source checkout the
  package runs from (an editable install); an installed wheel has none, so the env vars decide.
"""

from __future__ import annotations

import os
from pathlib import Path

DATA_ENV = "MARGNET_DATA"
PAPER_ENV = "MARGNET_PAPER_RESULTS"


def _shared() -> Path:
    here = Path.cwd().resolve().parent / "shared"
    checkout = Path(__file__).resolve().parents[3].parent / "shared"  # src/margnet/core/paths.py -> repo/..
    for cand in (here, checkout):
        if cand.is_dir():
            return cand
    return here


def data_dir(sub: str | None = None) -> Path:
    """The data folder (``$MARGNET_DATA``, else ``../shared/data``), or its sub-folder ``sub``."""
    env = os.environ.get(DATA_ENV)
    root = Path(env).expanduser() if env else _shared() / "data"
    return root / sub if sub else root


def paper_results_path() -> Path:
    """``$MARGNET_PAPER_RESULTS``, else ``$MARGNET_DATA/../reference/paper_results.json``, else ``../shared``'s."""
    env = os.environ.get(PAPER_ENV)
    if env:
        return Path(env).expanduser()
    data = os.environ.get(DATA_ENV)
    base = Path(data).expanduser().parent if data else _shared()
    return base / "reference" / "paper_results.json"
