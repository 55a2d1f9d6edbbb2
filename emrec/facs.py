"""FACS knowledge of the thesis: emotions, Action Units and their combinations.

The one place that knows the emotion list, the AU-combination codes of each
region (Table 5.3), the wrinkle states (Table 5.4) and the AU names (Table 5.1,
appendix A).
"""

from __future__ import annotations

import numpy as np

#: The seven classes, in the order of the thesis's confusion matrices (Figure 6.6).
EMOTIONS: tuple[str, ...] = ("happy", "surprised", "sad", "fearful", "angry", "disgusted", "neutral")

#: Other spellings found in dataset folder and file names, mapped to EMOTIONS.
EMOTION_ALIASES: dict[str, str] = {
    "happiness": "happy",
    "smiling": "happy",
    "smile": "happy",
    "joy": "happy",
    "surprise": "surprised",
    "sadness": "sad",
    "fear": "fearful",
    "afraid": "fearful",
    "anger": "angry",
    "disgust": "disgusted",
    "calm": "neutral",
}

#: AU-combination codes of ROI1 (brows, eyes) per emotion, Table 5.3. The code
#: is the AU numbers written one after another: 125 = AU1 + AU2 + AU5.
ROI1_CODES: dict[str, int] = {
    "neutral": 0,
    "happy": 6,
    "surprised": 125,
    "sad": 14,
    "fearful": 1245,
    "angry": 457,
    "disgusted": 9,
}

#: AU-combination codes of ROI2 (nose, mouth) per emotion, Table 5.3.
ROI2_CODES: dict[str, int] = {
    "neutral": 0,
    "happy": 1225,
    "surprised": 26,
    "sad": 1517,
    "fearful": 2025,
    "angry": 172324,
    "disgusted": 91025,
}

#: Both tables by ROI name (parameters.ROIS): the AU code an ROI's SVMs learn for each emotion.
ROI_CODES: dict[str, dict[str, int]] = {"roi1": ROI1_CODES, "roi2": ROI2_CODES}

#: The single AUs behind each code, so that 1225 reads as (12, 25) and not (1, 2, 25).
CODE_AUS: dict[int, tuple[int, ...]] = {
    0: (),
    6: (6,),
    125: (1, 2, 5),
    14: (1, 4),
    1245: (1, 2, 4, 5),
    457: (4, 5, 7),
    9: (9,),
    1225: (12, 25),
    26: (26,),
    1517: (15, 17),
    2025: (20, 25),
    172324: (17, 23, 24),
    91025: (9, 10, 25),
}

#: Wrinkle states per emotion (ROI1 between the brows, ROI2 between nose and mouth), Table 5.4.
WRINKLE_STATES: dict[str, tuple[int, int]] = {
    "neutral": (0, 0),
    "happy": (0, 1),
    "surprised": (0, 0),
    "sad": (0, 0),
    "fearful": (0, 0),
    "angry": (1, 0),
    "disgusted": (1, 1),
}

#: Names of the 16 AUs the system uses (Table 5.1, wording of appendix A).
AU_NAMES: dict[int, str] = {
    1: "Inner brow raiser",
    2: "Outer brow raiser",
    4: "Brow lowerer",
    5: "Upper lid raiser",
    6: "Cheek raiser",
    7: "Lid tightener",
    9: "Nose wrinkler",
    10: "Upper lip raiser",
    12: "Lip corner puller",
    15: "Lip corner depressor",
    17: "Chin raiser",
    20: "Lip stretcher",
    23: "Lip tightener",
    24: "Lip pressor",
    25: "Lips part",
    26: "Jaw drop",
}

#: Slots of the AU vector given to the emotion SVM: at most four AUs come from
#: ROI1 and three from ROI2 (section "Classification Example", equations 5.3, 5.4).
ROI1_SLOTS = 4
ROI2_SLOTS = 3


def canonical_emotion(word: str) -> str | None:
    """Return the emotion of EMOTIONS that `word` names, or None."""
    w = word.strip().lower()
    if w in EMOTIONS:
        return w
    return EMOTION_ALIASES.get(w)


def code_aus(code: int) -> tuple[int, ...]:
    """The single AUs of an AU-combination code (1245 -> (1, 2, 4, 5))."""
    try:
        return CODE_AUS[int(code)]
    except KeyError:
        raise ValueError(f"unknown AU-combination code {code}") from None


def au_vector(roi1_code: int, roi2_code: int) -> np.ndarray:
    """The zero-padded AU vector of equation 5.4.

    ROI1's AUs fill the first four slots and ROI2's the last three, zeros where a
    combination has fewer AUs: (1245, 2025) -> [1, 2, 4, 5, 20, 25, 0].
    """
    a1, a2 = code_aus(roi1_code), code_aus(roi2_code)
    v = np.zeros(ROI1_SLOTS + ROI2_SLOTS, dtype=np.float64)
    v[: len(a1)] = a1
    v[ROI1_SLOTS : ROI1_SLOTS + len(a2)] = a2
    return v


def emotion_training_table(extra_combinations: bool = True) -> tuple[np.ndarray, list[str]]:
    """Training rows of the emotion SVM (section 5.2.3 and 6.2.4, "SVM Classification").

    The seven rows of Table 5.3 and, with `extra_combinations`, every ROI1 x ROI2
    combination labelled with the emotion of its ROI2 part: the thesis found ROI2
    the more reliable region and gained about 3% with these rows.
    """
    rows, labels = [], []
    for emotion in EMOTIONS:
        rows.append(au_vector(ROI1_CODES[emotion], ROI2_CODES[emotion]))
        labels.append(emotion)
    if extra_combinations:
        for roi2_emotion in EMOTIONS:
            for roi1_emotion in EMOTIONS:
                if roi1_emotion == roi2_emotion:
                    continue
                rows.append(au_vector(ROI1_CODES[roi1_emotion], ROI2_CODES[roi2_emotion]))
                labels.append(roi2_emotion)
    return np.vstack(rows), labels


def describe_code(code: int) -> str:
    """Human-readable AUs of a code: '1+2+5 (Inner brow raiser, Outer brow raiser, Upper lid raiser)'."""
    aus = code_aus(code)
    if not aus:
        return "0 (no AU, relaxed face)"
    return "+".join(str(a) for a in aus) + " (" + ", ".join(AU_NAMES[a] for a in aus) + ")"
