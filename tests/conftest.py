"""Shared fixtures: repository paths, the CC BY London face fixtures, and the research-only
taiwanese set (used in place, never copied into the repository)."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
FIXTURES = REPO / "tests" / "fixtures"
#: The six London Set faces shipped as test fixtures (600x600, CC BY 4.0, see ATTRIBUTION.md).
FIXTURE_NAMES = tuple(f"london_00{i}_{e}.jpg" for i in (1, 2, 3) for e in ("neutral", "happy"))
SAMPLE_IMAGE = REPO / "emrec" / "data" / "sample_london_happy.jpg"
TAIWANESE = REPO.parent / "shared" / "datasets" / "taiwanese"


@pytest.fixture(scope="session")
def repo() -> Path:
    return REPO


@pytest.fixture(scope="session")
def fixtures_dir() -> Path:
    return FIXTURES


@pytest.fixture(scope="session")
def fixture_images() -> list[Path]:
    """The six London fixture faces, neutral and happy of three persons."""
    paths = [FIXTURES / n for n in FIXTURE_NAMES]
    missing = [p for p in paths if not p.is_file()]
    assert not missing, f"test fixtures missing: {missing}"
    return paths


@pytest.fixture(scope="session")
def sample_image() -> Path:
    """The sample image shipped inside the package."""
    assert SAMPLE_IMAGE.is_file(), SAMPLE_IMAGE
    return SAMPLE_IMAGE


@pytest.fixture(scope="session")
def taiwanese() -> Path:
    """The taiwanese set's folder (manifest.csv + images/), skipping where it isn't available."""
    if not (TAIWANESE / "manifest.csv").is_file():
        pytest.skip(f"taiwanese dataset not found at {TAIWANESE}: research-only data, not shipped")
    return TAIWANESE
