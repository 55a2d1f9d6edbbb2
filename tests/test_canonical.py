"""The canonical face (emrec.canonical): anchors where they belong, invariance to squeeze and size."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from emrec import Recognizer
from emrec.canonical import (
    CANONICAL_ANCHORS,
    CANONICAL_SIZE,
    GABOR,
    CanonicalFace,
    anchors,
    canonical_face,
    gabor_jets,
    gabor_vector,
    shape_free_face,
    shape_template,
    shape_vector,
    texture_vector,
    wrinkle_zone_points,
)
from emrec.imageio import read_image
from emrec.points import POINT_IDS

FIXTURES = Path(__file__).parent / "fixtures"


@pytest.fixture(scope="module")
def landmarks():
    return Recognizer(model=None, points="landmarks", align=True)


def _canonical(rec, image):
    a = rec.analyse(image)
    return a.parameters.canonical, a


def test_anchors_land_on_their_canonical_spots(landmarks):
    face, a = _canonical(landmarks, FIXTURES / "london_001_neutral.jpg")
    assert face.image.shape == (CANONICAL_SIZE, CANONICAL_SIZE) and face.image.dtype == np.uint8
    assert face.points.shape == (68, 2)  # the landmark backend carries all 68 points
    mpeg4 = a.face.to_input(a.points.as_array())
    mapped = anchors(mpeg4) @ face.transform[:, :2].T + face.transform[:, 2]
    np.testing.assert_allclose(mapped, CANONICAL_ANCHORS, atol=0.5)


def test_a_squeezed_image_gives_the_same_shape(landmarks):
    """The taiwanese images are squeezed vertically; the canonical face undoes that."""
    img = read_image(FIXTURES / "london_002_happy.jpg")
    squeezed = cv2.resize(img, (img.shape[1], int(img.shape[0] * 0.75)), interpolation=cv2.INTER_AREA)
    a, _ = _canonical(landmarks, img)
    b, _ = _canonical(landmarks, squeezed)
    plain = np.abs(shape_vector(a) - shape_vector(b)).mean()
    assert plain < 0.03, "in eye distances: a few hundredths, the landmarks' own jitter"
    # Without the canonical face, the 270x300 face's proportions change with the squeeze.
    ha, hb = _canonical(landmarks, img)[1].points, _canonical(landmarks, squeezed)[1].points
    eye_mouth = lambda p: p["8.1"][1] - (p["3.2"][1] + p["3.1"][1]) / 2  # noqa: E731
    width = lambda p: p["3.7"][0] - p["3.12"][0]  # noqa: E731
    assert abs(eye_mouth(ha) / width(ha) - eye_mouth(hb) / width(hb)) > 0.05


def test_a_larger_image_gives_the_same_canonical_face(landmarks):
    img = read_image(FIXTURES / "london_003_neutral.jpg")
    small = cv2.resize(img, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)
    a, _ = _canonical(landmarks, img)
    b, _ = _canonical(landmarks, small)
    assert np.abs(a.points - b.points).mean() < 1.5  # canonical pixels
    corr = np.corrcoef(texture_vector(a), texture_vector(b))[0, 1]
    assert corr > 0.85, "the same texture from either size (the large one is shrunk without aliasing)"


def test_mirroring_swaps_sides(landmarks):
    face, _ = _canonical(landmarks, FIXTURES / "london_002_happy.jpg")
    m = face.mirrored()
    np.testing.assert_array_equal(m.image, face.image[:, ::-1])
    # The person's right mouth corner (iBUG 48) of the mirror is the left one (54) flipped.
    assert m.points[48][0] == pytest.approx(CANONICAL_SIZE - 1 - face.points[54][0])
    assert m.points[48][1] == pytest.approx(face.points[54][1])
    back = m.mirrored()
    np.testing.assert_allclose(back.points, face.points)


def test_contour_points_give_a_canonical_face_too():
    a = Recognizer(model=None, points="contour").analyse(FIXTURES / "london_001_neutral.jpg")
    face = a.parameters.canonical
    assert face.points.shape == (len(POINT_IDS), 2)
    m = face.mirrored()
    i = POINT_IDS.index
    assert m.points[i("3.12")][0] == pytest.approx(CANONICAL_SIZE - 1 - face.points[i("3.7")][0])


def test_canonical_face_of_given_points():
    img = read_image(FIXTURES / "london_001_neutral.jpg")
    grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    rec = Recognizer(model=None, points="landmarks")
    a = rec.analyse(img)
    mpeg4 = a.face.to_input(a.points.as_array())
    face = canonical_face(grey, mpeg4)
    assert face.points.shape == (19, 2)
    np.testing.assert_allclose(anchors(face.points), CANONICAL_ANCHORS, atol=0.5)


def test_gabor_jets_find_the_stripes_wavelength_and_orientation():
    """Stripes across x of wavelength 8 px: the strongest filter is the 8 px one at orientation 0
    (cv2.getGaborKernel's theta 0 varies along x), at every point away from the border."""
    x = np.arange(CANONICAL_SIZE)
    stripes = np.tile(127 + 100 * np.cos(2 * np.pi * x / 8.0), (CANONICAL_SIZE, 1)).astype(np.uint8)
    points = np.array([[40.0, 40.0], [64.0, 64.0], [90.0, 80.0]])
    jets = gabor_vector(CanonicalFace(stripes, points, np.eye(2, 3))).reshape(len(points), -1)
    n_orient = GABOR["orientations"]
    assert jets.shape == (3, len(GABOR["wavelengths"]) * n_orient)
    best = jets.argmax(axis=1)
    assert set(best // n_orient) == {GABOR["wavelengths"].index(8.0)} and set(best % n_orient) == {0}
    # The magnitude hardly depends on where the point sits on a stripe (cosine and sine pair).
    assert jets[:, best[0]].std() < 0.05 * jets[:, best[0]].mean()


def test_gabor_jets_ignore_brightness_and_contrast(landmarks):
    face, _ = _canonical(landmarks, FIXTURES / "london_002_happy.jpg")
    dimmer = CanonicalFace((face.image * 0.6 + 40).astype(np.uint8), face.points, face.transform)
    a, b = gabor_vector(face), gabor_vector(dimmer)
    assert a.shape == (68 * len(GABOR["wavelengths"]) * GABOR["orientations"],)
    assert np.abs(a - b).mean() < 0.03 * np.abs(a).mean()


def test_wrinkle_zones_sit_where_the_wrinkles_are_and_mirror(landmarks):
    face, _ = _canonical(landmarks, FIXTURES / "london_001_neutral.jpg")
    zones = wrinkle_zone_points(face.points)
    assert zones.shape == (17, 2)
    p = face.points
    # The forehead points lie above the brows, the cheeks below the eyes, the chin below the lips.
    assert zones[0][1] < p[19][1] and zones[7][1] < p[24][1]
    assert zones[3][1] > p[41][1] and zones[10][1] > p[46][1]
    assert zones[16][1] > p[57][1]
    # The crow's feet lie outside the eyes, each on its own side.
    assert zones[2][0] < p[36][0] and zones[9][0] > p[45][0]
    # A mirrored face's zones are the face's, flipped, the sides swapped.
    m = wrinkle_zone_points(face.mirrored().points)
    flipped = zones.copy()
    flipped[:, 0] = CANONICAL_SIZE - 1 - flipped[:, 0]
    np.testing.assert_allclose(m, np.vstack([flipped[7:14], flipped[0:7], flipped[14:]]), atol=1e-9)
    jets = gabor_jets(face, zones)
    assert jets.shape == (17, len(GABOR["wavelengths"]) * GABOR["orientations"])
    # The same jets as at a face's own points.
    np.testing.assert_allclose(jets, gabor_vector(CanonicalFace(face.image, zones, face.transform)).reshape(17, -1))


def test_shape_free_face_puts_the_points_on_the_template(landmarks):
    face, _ = _canonical(landmarks, FIXTURES / "london_002_happy.jpg")
    other, _ = _canonical(landmarks, FIXTURES / "london_001_neutral.jpg")
    template = shape_template([other])
    # Symmetric: the template of a face and its mirror image's is its own mirror image.
    mirrored = CanonicalFace(other.image, template, other.transform).mirrored().points
    np.testing.assert_allclose(mirrored, template, atol=1e-9)
    # On its own points a face is left as it is (away from the border).
    same = shape_free_face(face, face.points)
    inner = np.s_[8:-8, 8:-8]
    assert np.abs(same.image[inner].astype(int) - face.image[inner]).mean() < 1.0
    # A dot drawn at a point moves to where the template has that point.
    for k in (30, 48, 57):
        dotted = np.zeros_like(face.image)
        cv2.circle(dotted, tuple(int(c) for c in np.rint(face.points[k])), 2, 255, -1)
        warped = shape_free_face(CanonicalFace(dotted, face.points, face.transform), template).image
        ys, xs = np.nonzero(warped > 128)
        assert np.hypot(xs.mean() - template[k][0], ys.mean() - template[k][1]) < 1.5, k


def test_the_shape_free_warp_is_the_sparse_products_bits_and_a_model_keeps_it(landmarks):
    """TemplateWarp.positions sums as scipy's CSR product did (the warp until the twenty-sixth
    session), bit for bit; a model file's warp is the one template_warp computes."""
    from scipy.sparse import csr_matrix

    from emrec.canonical import SHAPE_FREE_BORDER, TemplateWarp, template_warp
    from emrec.model import EmrecModel
    from emrec.recognizer import default_model_path

    face, _ = _canonical(landmarks, FIXTURES / "london_002_happy.jpg")
    template = shape_template([face])
    warp = template_warp(template)
    n_nodes = len(template) + len(SHAPE_FREE_BORDER)
    pixels = CANONICAL_SIZE * CANONICAL_SIZE
    rows = np.repeat(np.arange(pixels), 3)
    sparse = csr_matrix((warp.weights.ravel(), (rows, warp.indices.ravel())), shape=(pixels, n_nodes))
    rng = np.random.default_rng(0)
    for _ in range(20):
        nodes = np.vstack([template + rng.normal(0, 3, template.shape), SHAPE_FREE_BORDER])
        expected = sparse @ nodes.astype(np.float32)
        np.testing.assert_array_equal(warp.positions(nodes).view(np.uint32), expected.view(np.uint32))
    # Each pixel's weights are barycentric: they sum to one and place the template's pixel on itself.
    np.testing.assert_allclose(warp.weights.sum(axis=1), 1.0, atol=1e-5)
    grid = np.stack(np.meshgrid(np.arange(CANONICAL_SIZE), np.arange(CANONICAL_SIZE)), -1).reshape(-1, 2)
    np.testing.assert_allclose(warp.positions(np.vstack([template, SHAPE_FREE_BORDER])), grid, atol=1e-3)
    # The shipped model keeps its template's warp, and a damaged one is refused.
    md = EmrecModel.load(default_model_path("landmarks")).metadata
    kept = TemplateWarp.from_json(md["single_template_warp"], n_nodes)
    fresh = template_warp(np.asarray(md["single_template"], np.float64))
    np.testing.assert_array_equal(kept.indices, fresh.indices)
    np.testing.assert_array_equal(kept.weights, fresh.weights)
    with pytest.raises(ValueError, match="not the warp"):
        TemplateWarp.from_json(md["single_template_warp"], n_nodes - 1)
