"""Numbers the thesis gives, and the few emrec chooses where the thesis is silent.

Every rule of the pipeline that comes from the thesis takes its number from here,
so that a reader can check them against the text in one place.
"""

from __future__ import annotations

# --- Face acquisition (section 5.2.1) ---------------------------------------------------------
#: Size of the normalised face, width x height ("resizes all detected faces to 270 x 300 pixels").
FACE_WIDTH = 270
FACE_HEIGHT = 300

#: The Haar box ends at the mouth; the thesis extends it "to detect the chin as well" without a
#: number. 10% of the box height puts eyes, nose and mouth inside the zones of Figure 5.5 on
#: RaFD-like and taiwanese faces (eyes ~0.36, nose bottom ~0.60, mouth ~0.72 of the height);
#: a larger value pushes the eyes across the ROI split.
CHIN_EXTENSION = 0.10

#: Smallest face (box side, input pixels) from which 270x300 is still worth making (not in the
#: thesis). London faces placed in a 640x480 frame (benchmarks/bench_face_size.py, the default
#: model, 7-class / neutral vs happy): 64% / 88% at 128 px, 56% / 83% at 64, 54% / 79% at 48, 43% /
#: 68% at 40; at 32 px, with this limit lowered (exploration, half the set), 37% / 73%: the
#: features are a few pixels wide. It was 64 until the eighteenth session, which refused the
#: ~60 px face of a person 3 m from a VGA camera.
MIN_FACE_SIZE = 40

# --- Region segmentation (section 5.2.1, Figures 5.4-5.8) --------------------------------------
#: ROI1 / ROI2 are split at half the face height.
ROI_SPLIT = 0.5
#: Permitted zones reach one third of the face height above and below the split line.
PERMITTED_ZONE_HEIGHT = 1.0 / 3.0

# --- Feature detection (section 5.2.2) ----------------------------------------------------------
#: "Merely contours with over nine points ... are classified to facial components."
COMPONENT_MIN_POINTS = 9
#: "Merely contours which consist of over 40 points and which are located in the wrinkle zones
#: are classified as wrinkles."
WRINKLE_MIN_POINTS = 40
#: A wrinkle beside the nose must also be this many face pixels high (a furrow, not a blob;
#: see contours.detect_contours): not in the thesis, chosen on taiwanese wrinkle states per emotion.
NASOLABIAL_MIN_HEIGHT = 15
#: Algorithm 3: a contour is permitted when more than half of its points lie in the zone.
PERMITTED_SHARE = 0.5
#: Algorithm 4: "A variance of two ensures that at least one point is found."
MIDDLE_TOLERANCE = 2
#: A component is its widest contour piece plus the pieces overlapping it horizontally within
#: this many of its widths above or below (the lids of an open eye, the lips of an open mouth
#: reach ~0.7 widths); not in the thesis, which takes the whole zone (see contours._component).
DOMINANT_REACH = 0.5
#: A brow or eye piece that keeps clear of its zone's border must be this share of the face width
#: wide to be the feature (an eye is ~16%, a brow ~20%); where none is, the pieces reaching the
#: border are used without their points within BORDER_TRIM (share of the face width) of it
#: (contours._component). Not in the thesis, which takes the whole zone.
COMPONENT_MIN_WIDTH = 0.07
BORDER_TRIM = 0.03
#: The lip line is searched within this share of the face width either side of the centre (the
#: mouth corners lie at ~0.33 / 0.66 of the width), and the nose / mouth line lies at least
#: LIP_GAP face pixels above it (the upper lip is ~11 px high on the 300 px face, frl_london ground truth;
#: 16 rather than 12 keeps the philtrum's shadow above the upper lip among the mouth, not the
#: nose's lowest point 9.15, which every ROI2 distance starts from: taiwanese emotion accuracy by
#: distances 34.83% -> 36.04% over 3 seeds, 14 gave 34.96%, 20 35.80%; at blur 7
#: (contours.EdgeOptions) 12 / 16 / 20 / 24 gave 36.29% / 37.13% / 37.32% / 37.38%, frl_london
#: NME 0.1091 at 16 and 20, 0.1096 at 24).
MOUTH_HALF_WIDTH = 0.15
#: A contour pass whose lips (the mouth's points within LIP_BAND rows of its densest row, the
#: band the mouth corners were searched in, points.MOUTH_CORNER_BAND, when this was chosen; that
#: is 7 now, this stays 10 as measured) are narrower than MIN_LIP_WIDTH of the face width
#: (points.MIN_MOUTH_WIDTH, the plausibility check) is run again on ROI2 with a lighter blur
#: (contours.EdgeOptions.fallback_blur_roi2; points failing there trigger it too).
LIP_BAND = 10
MIN_LIP_WIDTH = 0.15
#: Eye corners (points.contour_points): outwards from the eye's middle, the last column whose lid
#: points span at least EYE_CORNER_SPREAD rows, across gaps of up to CORNER_GAP narrower columns.
#: A single crease or shadow line beyond the corner, traced on both sides by findContours, spans
#: two rows. Not in the thesis (its corners are the component's extreme points); frl_london NME
#: of the four corners 0.148 -> 0.112 (3, 4 and 6 rows alike), taiwanese failures unchanged.
#: The same rule on the mouth made closed mouths too narrow (their lips are one line).
#: Where the corners so found are less than CORNER_MIN_SHARE of the extreme points' width apart
#: (the lids of a squinting eye are one line), the extreme points stay the corners.
EYE_CORNER_SPREAD = 3
CORNER_GAP = 3
CORNER_MIN_SHARE = 0.5
LIP_GAP = 20

# --- Parameters (section 6.2.4, "Parameter Scaling") --------------------------------------------
#: Distances range 0..250 and are divided by 250; angles range 0..360 and are divided by 360.
DISTANCE_SCALE = 250.0
ANGLE_SCALE = 360.0

# --- SVM training (section 6.2.4, "SVM Parameters"; OpenCV's CvSVM::train_auto grids) ---------
#: C = 0.1 * 5^k: OpenCV's default C grid (min 0.1, max 500, log step 5); Tables 6.3-6.5 hold
#: 0.5, 62.5 and 312.5 from it.
C_GRID = tuple(round(0.1 * 5**k, 10) for k in range(6))
#: gamma = 1e-5 * 15^k: OpenCV's default gamma grid (min 1e-5, max 0.6, log step 15); Tables
#: 6.3-6.5 hold 0.00225 and 0.50625 from it.
GAMMA_GRID = tuple(round(1e-5 * 15**k, 12) for k in range(5))
#: train_auto's default number of cross-validation folds.
CV_FOLDS = 10
#: Used when a training set is too small for cross-validation: the thesis trained its two smallest
#: partitions with the parameters of partition 3 (Table 6.5, section 6.2.4).
FIXED_PARAMETERS = {
    "roi1_distances": (312.5, 0.50625),
    "roi1_angles": (62.5, 0.50625),
    "roi2_distances": (62.5, 0.50625),
    "roi2_angles": (62.5, 0.50625),
    "emotion": (0.5, 0.00225),
}


# --- What the interfaces offer (kept here, light to import, so that a command line can list them
# without loading the recogniser) ------------------------------------------------------------------
#: The feature-point backends: the thesis's contours (section 5.2.2) and dlib's landmarks.
POINT_BACKENDS = ("contour", "landmarks")
#: The emotion stages: the thesis's (its third SVM on the two ROIs' AU codes, Table 5.3), the
#: fusion of both ROIs' scores and wrinkle states, and the single-phase classifier (emrec.emotion).
EMOTION_STAGES = ("thesis", "fusion", "single")
