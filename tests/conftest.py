"""Shared fixtures: repository paths, the CC BY London face fixtures, and the research-only
taiwanese set (used in place, never copied into the repository)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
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


#: Images of several faces: London fixtures pasted (file, scale, top-left corner) on a grey canvas,
#: largest first. The third face's box is under MIN_FACE_SIZE: found with a small
#: DetectorOptions.min_face_fraction, refused by the normalisation.
PASTED_FACES = (("london_001_neutral.jpg", 1.0, (0, 0)), ("london_002_happy.jpg", 0.6, (600, 120)),
                ("london_003_happy.jpg", 0.17, (975, 200)))


def _paste_faces(n: int = 2, tilt: float = 0.0, width: int | None = None) -> tuple[np.ndarray, list[tuple[int, int, int, int]]]:
    """The first n PASTED_FACES on a canvas 600 high and `width` wide (default 960 for two, 1100
    for three), each turned by `tilt` degrees about its centre: (BGR canvas, the region
    [x, y, w, h] of each pasted image)."""
    canvas = np.full((600, width or (960 if n == 2 else 1100), 3), 200, np.uint8)
    regions = []
    for name, scale, (x, y) in PASTED_FACES[:n]:
        img = cv2.imread(str(FIXTURES / name))
        if scale != 1.0:
            img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        h, w = img.shape[:2]
        if tilt:
            m = cv2.getRotationMatrix2D((w / 2, h / 2), tilt, 1.0)
            img = cv2.warpAffine(img, m, (w, h), borderMode=cv2.BORDER_REPLICATE)
        canvas[y : y + h, x : x + w] = img
        regions.append((x, y, w, h))
    return canvas, regions


@pytest.fixture(scope="session")
def paste_faces():
    """paste_faces(n=2, tilt=0.0, width=None) -> (canvas, regions): an image of several London faces."""
    return _paste_faces


@pytest.fixture(scope="session")
def two_faces_image(tmp_path_factory) -> Path:
    """london_001_neutral at full size and london_002_happy at 60% beside it, as a PNG file."""
    path = tmp_path_factory.mktemp("two_faces") / "two_faces.png"
    assert cv2.imwrite(str(path), _paste_faces(2)[0])
    return path


#: The side of each tile of group_image: a face of ~1/6 of the image's height, under the default
#: smallest face (1/5 of the shorter side).
GROUP_TILE = 300


@pytest.fixture(scope="session")
def group_image(tmp_path_factory) -> tuple[Path, int]:
    """Twelve London fixture faces in a 4 x 3 grid of tiles (1200x900), as a JPEG: (path, tile side)."""
    tiles = [cv2.resize(cv2.imread(str(FIXTURES / n)), (GROUP_TILE, GROUP_TILE)) for n in FIXTURE_NAMES]
    grid = np.vstack([np.hstack([tiles[(r * 4 + c) % 6] for c in range(4)]) for r in range(3)])
    path = tmp_path_factory.mktemp("group") / "group.jpg"
    assert cv2.imwrite(str(path), grid)
    return path, GROUP_TILE
