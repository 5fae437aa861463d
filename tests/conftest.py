"""Shared fixtures: paths to ../shared, seeded RNGs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED = REPO.parent / "shared"
BROAD_DIR = SHARED / "data" / "broad"
PAPER_RESULTS = SHARED / "reference" / "paper_results.json"


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(scope="session")
def broad_dir():
    if not BROAD_DIR.is_dir():
        pytest.skip(f"BROAD data not found at {BROAD_DIR} (../shared is absent)")
    return BROAD_DIR


@pytest.fixture
def paper_results():
    import json

    if not PAPER_RESULTS.is_file():
        pytest.skip(f"{PAPER_RESULTS} not found (../shared is absent)")
    return json.loads(PAPER_RESULTS.read_text())
