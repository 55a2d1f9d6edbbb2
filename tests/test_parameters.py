"""Distances (Table 5.2), angles (equation 5.2), wrinkle states and scaling (6.2.4)."""

import math

import numpy as np
import pytest

from emrec.parameters import ANGLES, DISTANCES, angle, average_symmetric, distance, extract_parameters
from emrec.points import POINT_IDS, FeaturePoints


def _points(**overrides):
    base = {pid: (float(i * 10), float(i * 7 % 90)) for i, pid in enumerate(POINT_IDS)}
    base.update(overrides)
    return FeaturePoints(base)


def test_distance_is_axis_aligned_absolute_difference():
    p = _points(**{"4.2": (100.0, 80.0), "3.8": (110.0, 112.0)})
    assert distance(p, "y", "4.2", "3.8") == 32.0
    assert distance(p, "x", "4.2", "3.8") == 10.0


def test_angle_in_degrees():
    o = np.array([0.0, 0.0])
    assert angle(o, np.array([1.0, 0.0]), np.array([0.0, 2.0])) == pytest.approx(90.0)
    assert angle(o, np.array([1.0, 0.0]), np.array([-1.0, 0.0])) == pytest.approx(180.0)
    assert angle(o, np.array([1.0, 1.0]), np.array([1.0, 0.0])) == pytest.approx(45.0)
    assert angle(o, o, np.array([1.0, 0.0])) == 0.0


def test_table_5_2_names_and_counts():
    # Nine basic distances plus five on the second half; d41/d42 measured in x and in y.
    names = [n for roi in DISTANCES.values() for n, *_ in roi]
    assert len(names) == 16 and len(set(names)) == 16
    assert ("d61", "y", "8.2", "8.1") in DISTANCES["roi2"]
    # Six basic angles, one additional, five on the second half = 12.
    assert sum(len(v) for v in ANGLES.values()) == 12


def test_vectors_end_with_wrinkle_state_and_are_scaled():
    p = _points(**{"8.4": (90.0, 220.0), "8.3": (180.0, 222.0)})
    params = extract_parameters(p, {"roi1": 0, "roi2": 1})
    d2 = params.vector("distances", "roi2", scaled=True)
    raw = params.values["distances"]["roi2"]
    names = params.names["distances"]["roi2"]
    assert names[-1] == "wrinkle" and d2[-1] == 1.0
    assert d2[names.index("d81")] == pytest.approx(90.0 / 250)
    unscaled = params.vector("distances", "roi2", scaled=False)
    assert unscaled[-1] == 250.0 and unscaled[0] == raw[0]
    a1 = params.vector("angles", "roi1", scaled=True)
    assert a1[-1] == 0.0 and np.all((a1[:-1] >= 0) & (a1[:-1] <= 0.5))
    assert params.vector("angles", "roi2", scaled=False)[-1] == 360.0
    assert len(params.vector("distances", "roi1")) == 9 and len(params.vector("angles", "roi2")) == 5


def test_average_symmetric_halves_the_pairs():
    p = extract_parameters(_points(), {"roi1": 1, "roi2": 0})
    names = p.names["distances"]["roi1"]
    v = p.values["distances"]["roi1"]
    avg = average_symmetric(v, names)
    assert len(avg) == 5  # four pairs + wrinkle
    assert avg[0] == pytest.approx((v[names.index("d01")] + v[names.index("d02")]) / 2)
    assert avg[-1] == 1.0


def test_as_dict_has_every_name():
    d = extract_parameters(_points(), {"roi1": 0, "roi2": 0}).as_dict()
    assert {"d01", "d81", "wrinkle_roi1", "wrinkle_roi2"} <= set(d["distances"])
    assert {"a51", "a61"} <= set(d["angles"])
    assert all(math.isfinite(x) for x in d["angles"].values())
