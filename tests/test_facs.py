"""Table 5.3 / 5.4 mapping and the AU vector of equations 5.3, 5.4."""

import numpy as np
import pytest

from emrec import facs


def test_table_5_3_codes():
    assert facs.ROI1_CODES == {"neutral": 0, "happy": 6, "surprised": 125, "sad": 14, "fearful": 1245, "angry": 457, "disgusted": 9}
    assert facs.ROI2_CODES == {"neutral": 0, "happy": 1225, "surprised": 26, "sad": 1517, "fearful": 2025, "angry": 172324, "disgusted": 91025}


def test_codes_split_into_single_aus():
    assert facs.code_aus(1225) == (12, 25)
    assert facs.code_aus(172324) == (17, 23, 24)
    assert facs.code_aus(0) == ()
    with pytest.raises(ValueError):
        facs.code_aus(1234)


def test_au_vector_is_equation_5_4():
    # The thesis's classification example: ROI1 1245, ROI2 2025 -> v = 1, 2, 4, 5, 20, 25, 0.
    assert facs.au_vector(1245, 2025).tolist() == [1, 2, 4, 5, 20, 25, 0]
    # Fewer AUs in ROI1: the zeros go behind ROI1's AUs.
    assert facs.au_vector(125, 1225).tolist() == [1, 2, 5, 0, 12, 25, 0]
    assert facs.au_vector(0, 0).tolist() == [0] * 7


def test_emotion_training_table_with_and_without_extra_combinations():
    X, labels = facs.emotion_training_table(extra_combinations=False)
    assert X.shape == (7, 7) and labels == list(facs.EMOTIONS)
    X, labels = facs.emotion_training_table(extra_combinations=True)
    assert X.shape == (49, 7)
    # Every ROI1 x ROI2 combination is labelled with the emotion of its ROI2 part (6.2.4):
    # AU6 + AU20 + AU25 is fearful.
    row = facs.au_vector(6, 2025)
    assert labels[next(i for i, r in enumerate(X) if np.array_equal(r, row))] == "fearful"
    assert len({tuple(r) for r in X}) == 49


def test_aliases_and_names():
    assert facs.canonical_emotion("Smiling") == "happy"
    assert facs.canonical_emotion("contemptuous") is None
    assert set(facs.AU_NAMES) == {1, 2, 4, 5, 6, 7, 9, 10, 12, 15, 17, 20, 23, 24, 25, 26}
    assert "Inner brow raiser" in facs.describe_code(14)
    assert facs.WRINKLE_STATES["disgusted"] == (1, 1)
