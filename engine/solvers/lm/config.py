"""Defaults and tunables of the LM fit (engine/solvers/lm), each with the reason for its value.

Read at run time as ``config.NAME`` by the fit, so a test may patch one. Units: mm, degrees,
pixels of a pyramid level ("level px"); a pyramid factor f is 1/f resolution. The search's finger
starts are named hand shapes (:data:`engine.model.shapes.SEARCH_STARTS`).
"""

from __future__ import annotations

from typing import NamedTuple

#: Pyramid factors of the silhouette mode, coarse to fine (1/4 resolution widens the basin of the
#: pull term four times; full resolution gives the precision).
PYRAMID = (4, 2, 1)
#: Cauchy scale of the pull rows per pyramid factor, mm: wide at the coarse level so that a wrong
#: finger is still pulled from afar, narrow at the end so that noise and phantom outlines do not bias.
CAUCHY_MM = {4: 12.0, 2: 6.0, 1: 3.0}
#: Cauchy scale of the push rows per pyramid factor, mm (0: plain squares). Robust at the coarse
#: level: a finger that is wrong sticks far out of the silhouettes, and plain squares would let it
#: drag the palm and the global pose after it; at the finer levels the push is exact least squares.
CAUCHY_PUSH_MM = {4: 8.0}
#: Iterations per pyramid factor from rest and when tracking (the LM usually stops earlier).
ITERS_REST = {4: 14, 2: 8, 1: 10}
ITERS_TRACK = {4: 0, 2: 3, 1: 5}
#: Contour points per camera per pyramid factor (the pull rows): about one per 3-6 outline pixels
#: (a factor not named here gets CONTOUR_POINTS_OTHER).
CONTOUR_POINTS = {4: 80, 2: 160, 1: 240}
CONTOUR_POINTS_OTHER = 320
#: Push rows use every k-th vertex at each pyramid factor (the mesh has 4820; coarse needs fewer).
VERTEX_STRIDE = {4: 4, 2: 2, 1: 2}
#: The model itself (push and outline vertices) is every k-th vertex at each pyramid factor: the
#: row kernel's cost is its vertex loop, and a coarse pixel is 2-4 times a full one. 3 is coprime
#: with the 20 vertices of a capsule ring (the subset covers every side); 2 keeps 10 per ring, 36 deg
#: apart, still inside the 41 deg outline band of OUTLINE_COS. Full resolution uses every vertex.
MODEL_SUBSET = {4: 3, 2: 2, 1: 1}
#: A vertex lies on the model's outline in a view when |cos(normal, view ray)| is below this:
#: sin(18 deg) is the capsules' angular spacing (20 segments), so every ring has outline vertices.
OUTLINE_COS = 0.35
#: Observed contours shorter than this (level px) are speckle, not hand outline.
MIN_CONTOUR_PX = 8
#: Margin of the distance-transform crop around the mask, level px (beyond it: clamp + distance).
CROP_MARGIN_PX = 12
#: Weight of the pull rows relative to the push rows (squares): push rows are per vertex and
#: only exist where the model sticks out; pull rows are a fixed sample of the outline.
W_PULL = 1.0
#: Global-pose search (module doc): per candidate SEARCH_GLOBAL_ITERS iterations with the fingers
#: held, then SEARCH_ALL_ITERS with everything free.
SEARCH_GLOBAL_ITERS, SEARCH_ALL_ITERS = 2, 8
#: Kept candidates differ by at least this rotation (silhouettes make near-duplicates score alike).
SEARCH_SEPARATION_DEG = 45.0
#: The fixed rotation set of the search: long-axis directions (Fibonacci sphere) x rolls about it
#: (about 40 deg apart), scored on every SEARCH_VERTEX_STRIDE-th vertex (23: coprime with the
#: 20 vertices of a ring, so the subset covers every side of every capsule; 210 vertices).
SEARCH_DIRECTIONS, SEARCH_ROLLS, SEARCH_VERTEX_STRIDE = 24, 6, 23
#: The hull's principal axes (the first candidates) come from at most this many of its voxel
#: centres, evenly subsampled: plenty for a 3 x 3 covariance, and bounded on fine hulls.
SEARCH_AXES_POINTS = 20000
#: Candidates kept per finger start (the best that differ by SEARCH_SEPARATION_DEG).
SEARCH_PER_START = 5
#: The search's quality gate (silhouette mode): a candidate whose coarse objective per observed
#: contour point is below this (mm^2) is taken as found and ends the search. At the true pose it
#: is 0.5-0.7 with exact masks (4, 6 or 8 cameras), 0.9-1.1 with the benchmark's calibration
#: error and 1.1-1.7 with its mask noise; a wrong finger or orientation gives 4 or more. A gate
#: that is not met only costs search time.
SEARCH_GATE = 2.0
#: The silhouettes' own noise floor (engine/solvers/lm/lost.py ``noise_floor``): FLOOR_EXACT +
#: FLOOR_ROUGH x (the outline's roughness in mm, ``outline_roughness`` with a Gaussian of
#: ROUGH_SIGMA_PX)^2 is what a correct fit of the rig's hand leaves (measured at the truth, 8
#: cameras 640x480, natural poses of seed 7: 0.09-0.10 on exact masks, 0.32-0.38 with 1 px of
#: outline noise, whose roughness is 0.58 px). It sets the polish's gate (POLISH_MARGIN).
FLOOR_EXACT, FLOOR_ROUGH, ROUGH_SIGMA_PX = 0.09, 2.4, 1.0
#: The gate on the final objective (full resolution, mm^2 per contour point): above it the finger
#: search runs once more at the next coarser level and the better of the two refined fits is kept,
#: and a fit with its anatomy suspect or its objective concentrated on a few contour points
#: (CONCENTRATED_RATIO) gets the widened search. It stays absolute. A gate following the noise
#: floor (floor + 0.06 + 0.25 x the noise's share: 0.15 on exact masks, 0.45 with 1 px noise) was
#: tried in session 7: on training seed 7 it righted four natural poses with a hidden digit, but
#: on exact masks it sent `make demo`'s pose into the widened search, which kept a ring DIP 20 deg
#: off at a 1.5 % lower objective (a digit hidden in the fist: the silhouettes cannot tell), and
#: on the held-out seed it changed nothing on exact masks and lost a rig pose with noise.
FINAL_GATE = 0.4
#: A fit whose final objective per contour point is more than CONCENTRATED_RATIO times the median
#: squared distance of its outline from the model is carried by a few contour points: a digit
#: wrong (seed 7 natural, exact masks: a middle finger 42 deg off at 8.3; correct fits of the rig's
#: hand at most 2.7, exact or with 1 px of noise).
CONCENTRATED_RATIO = 3.0
#: Finger search (module doc): per-digit shape hypotheses, a coarse grid over each digit's range.
#: Fingers: MP flexion {0, 45, 85} x (PIP, DIP) {(0, 0), (50, 30), (100, 60)}, and the straight
#: finger abducted either way; the thumb: CM flexion {0, 50} x CM abduction {0, 40} x (MP, IP)
#: {(0, 0), (40, 30)}. Values are clamped to the rig's limits.
FINGER_SHAPES = tuple(
    {"mp.flex": mp, "pip.flex": pip, "dip.flex": dip}
    for mp in (0.0, 45.0, 85.0)
    for pip, dip in ((0.0, 0.0), (50.0, 30.0), (100.0, 60.0))
) + ({"mp.abd": 15.0}, {"mp.abd": -15.0})
THUMB_SHAPES = tuple(
    {"cm.flex": cf, "cm.abd": ca, "mp.flex": mf, "ip.flex": ip}
    for cf in (0.0, 50.0)
    for ca in (0.0, 40.0)
    for mf, ip in ((0.0, 0.0), (40.0, 30.0), (75.0, 70.0))
)
#: The finger search's curls: per finger (the thumb has no DIP) its MP flexion and abduction kept
#: and its (PIP, DIP) flexions set to each of these (DIP 2/3 of PIP, as natural hands hold them):
#: a finger whose root is right and whose middle and tip are not, which no shape of the grid
#: above is near (a grid MP of 45 or 85 for a root at 65 deg: natural grasp, seed 3, pose 18).
FINGER_CURLS = ((0.0, 0.0), (35.0, 23.0), (70.0, 47.0), (105.0, 70.0))
#: Per digit the FINGER_TRY best-scored shapes get FINGER_ITERS LM iterations on that digit's
#: DOFs; up to FINGER_SWEEPS sweeps over the digits, on the FINGER_CANDIDATES best distinct
#: orientations of the search.
FINGER_TRY, FINGER_ITERS, FINGER_SWEEPS, FINGER_CANDIDATES = 2, 3, 2, 3
#: The finger search's hypotheses are scored and fitted on every FINGER_SUBSET-th vertex (7:
#: coprime with the 20 of a ring, about 20 per finger link).
FINGER_SUBSET = 7
#: The fit's own lost rule (engine/solvers/lm/lost.py, silhouette mode, full resolution; every
#: vertex in the outline, every LOST_VERTEX_STRIDE-th tested for the push as at the final stage,
#: which costs a fifth of testing every vertex): a vertex counts as far outside when it lies more
#: than LOST_PUSH_MM outside a silhouette that sees it, a contour point as unexplained when it lies
#: more than LOST_PULL_MM from the model's outline; contour points more than LOST_WRIST_MM proximal
#: of the model's wrist (along its long axis, LOST_AXIS_MM of it projected) may be the forearm's
#: and are not counted, nor are the contour points of a view that sees less than
#: LOST_AXIS_MIN_SIN of that axis (sin of its angle to the view ray: it looks along the arm, whose
#: outline surrounds the hand's). The fit looks lost when more than LOST_FAR_OUTSIDE of some
#: digit's phalanges are far outside, or more than LOST_UNEXPLAINED of the counted contour points
#: are unexplained. The measured distributions behind the values: lost.py's module doc.
LOST_PUSH_MM, LOST_PULL_MM, LOST_WRIST_MM = 6.0, 8.0, 10.0
LOST_AXIS_MM, LOST_AXIS_MIN_SIN, LOST_VERTEX_STRIDE = 40.0, 0.5, 2
LOST_FAR_OUTSIDE, LOST_UNEXPLAINED = 0.01, 0.05
#: The fingers' interpenetration (engine.model.contact). A fit whose fingers overlap by more than
#: LOST_CONTACT_MM looks lost (true poses of the rig's own hand overlap by at most 3.5 mm:
#: fingers pressed together; 105 natural poses, seed 0), so its widened search runs. As a term
#: of the objective (rows of weight W_CONTACT per mm of overlap beyond CONTACT_FREE_MM; the fit's
#: ``contact_weight``) it is off by default: a finger on its way out of a tangle must pass
#: through its neighbour, and the term bars the way (measured: issue 12's half-fist in Blender
#: from rest, finger max error 1.2 deg without it, 55 with W_CONTACT 5 and no coupling prior).
CONTACT_FREE_MM, W_CONTACT, LOST_CONTACT_MM = 3.0, 0.0, 6.0
#: Anatomical coupling of neighbouring fingers (the extensor's juncturae tendinum and the shared
#: flexor profundus: with the middle finger curled the ring finger cannot stay straight, and the
#: ring and little finger move together): the MP flexions of COUPLING_PAIRS may differ by
#: COUPLING_FREE_DEG for free, beyond it by W_COUPLING mm of residual per degree. Measured on
#: the pose sets (engine.synth.poses, seeds 0-2): natural poses differ by at most 31 (middle and
#: ring) and 33 deg (ring and little), the other classes by at most 10 (the random class, which
#: ignores anatomy, by up to 98). The index finger is independent (pointing) and has no pair.
#: As priors of the objective (this and the abduction in flexion below; the fit's
#: ``coupling_weight``) they are off by default (W_COUPLING 0): at 1 mm per degree they helped the
#: natural poses from rest (seed 1, 12 poses: mean finger error 2.2 -> 0.7 deg) but changed the
#: search's path elsewhere (a pointing hand seen by 4 cameras came out 3.4 deg median instead of
#: 0.5), while as lost tests alone, which send a tangled fit to the widened search, they gave the
#: same natural result (0.8 deg, no wrong natural pose) with nothing else changed.
COUPLING_PAIRS = (("middle", "ring"), ("ring", "little"))
COUPLING_FREE_DEG, W_COUPLING = 45.0, 0.0
#: Abduction in flexion (the MP joint's collateral ligaments tighten as it flexes): a finger's MP
#: abduction may use its whole range when the MP is straight, only ABD_FLEXED_DEG either way at
#: ABD_LOCK_FLEX_DEG of flexion, linearly between; beyond it W_COUPLING mm of residual per
#: degree. Measured on the pose sets: natural poses with an MP flexed over 50 deg abduct it by at
#: most 10 deg, the other classes by 5 (random poses, which ignore anatomy: 36).
COUPLING_ABD_FINGERS = ("index", "middle", "ring", "little")
ABD_FLEXED_DEG, ABD_LOCK_FLEX_DEG = 10.0, 90.0
#: A fit whose coupled fingers are more than COUPLING_FREE_DEG + LOST_COUPLING_DEG apart looks
#: lost (its widened search tries the four fingers curled together).
LOST_COUPLING_DEG = 5.0
#: A fit with a finger's MP abducted more than LOST_ABD_DEG beyond what its flexion allows (the
#: rule above) looks lost: a finger pushed sideways into a gap its tangled neighbours left.
#: Measured from rest on the rig's own hand (105 natural poses, seed 7): correct fits exceed the
#: rule by at most 1.4 deg, a tangle that went unflagged by 27.
LOST_ABD_DEG = 10.0
#: Softer anatomical bounds (engine/solvers/lm/lost.py ``suspect``): a fit from rest whose final
#: objective is above the final gate (FINAL_GATE) and whose fingers pass one of these also gets
#: the widened search (it is not flagged lost). True poses of the rig's hand (natural, seed 7)
#: exceed the abduction rule by at most 1.4 deg; silent tangles of the same set (poses 37 and
#: 84: finger mean 8.4 and 9.6 deg) overlap by 3.1 and 4.0 mm, exceed the abduction rule by 6.4
#: and 10 deg and the coupling band by up to 4 deg, where their truths are at most 0.8 mm, -8.7
#: deg and -28 deg.
SUSPECT_CONTACT_MM, SUSPECT_COUPLING_DEG, SUSPECT_ABD_DEG = 3.5, 0.0, 3.0
#: The DIP follows the PIP (the oblique retinacular ligament and the one flexor profundus: natural
#: hands keep the DIP near 2/3 of the PIP, a soft prior, not a rule; ../shared/notes/method.md):
#: the LM's default ``dip_prior``, W_DIP squared mm of residual per squared degree that a DIP
#: departs from 2/3 of its PIP (0.1 mm per degree: 30 deg off weighs like one contour point 3 mm
#: off, next to the thousands of rows the silhouettes give). It decides only where the images
#: cannot: a DIP hidden inside a fist, which the fit otherwise leaves wherever the search put it.
#: Measured on training seeds (never the held-out one; on the hull before issue 15 padded its
#: empty test by 1 px), from rest unless said: 105 natural poses
#: of the rig's own hand (seed 7) 3 wrong -> 1, mean finger error 1.20 -> 1.01 deg; generated
#: subjects (seed 3, 21 poses each, default rig, 1 px noise) finger median, rest / tracking:
#: the rig 0.92 -> 0.90 / 0.83 -> 0.83, proportions 2.56 -> 2.33 / 2.14 -> 2.16, organic with its
#: arm 3.48 -> 3.83 / 3.12 -> 2.98 (its mean 6.28 -> 5.66, MPJPE 8.3 -> 4.8 mm, fits over 20 mm
#: 2 -> 0). The price, on poses that ignore the rule: a random-class DIP 71 deg off 2/3 of its
#: PIP, fitted from the truth, comes out 2 deg nearer the rule (tests/engine/solvers/lm/test_lost.py).
W_DIP = 0.01
#: The widened search of a fit from rest that looks lost (engine/solvers/lm/widen.py): at most
#: WIDEN_FACTOR times the LM iterations the normal path used (at least WIDEN_MIN_ITERS, never past
#: ``max_iter``), so a lost fit costs at most three times a normal one. The fingers' joint
#: hypotheses: HAND_CURLS are (MP, PIP, DIP) flexions (straight, a third, two thirds and fully
#: curled, DIP about 2/3 PIP) of every finger, all combinations scored, the HAND_TRY best given
#: HAND_ITERS LM iterations on everything before the finger search; then the finger search from
#: WIDEN_ORIENTATIONS more distinct orientations.
WIDEN_FACTOR, WIDEN_MIN_ITERS, WIDEN_ORIENTATIONS = 2.0, 200, 3
HAND_CURLS = ((0.0, 0.0, 0.0), (30.0, 35.0, 25.0), (60.0, 70.0, 45.0), (85.0, 100.0, 65.0))
HAND_TRY, HAND_ITERS = 3, 8
#: The widened search's first attempt: the kept fit turned 180 deg about each of its own axes,
#: each given the search's short coarse fit; the best turn gets the finger search only if its
#: coarse objective is within TURN_KEEP times the kept fit's (a turn of a right orientation
#: scores several times worse).
TURN_KEEP = 1.5
#: The widened search's flip search (its step 0d, a rig without a forearm; engine/solvers/lm/widen.py
#: ``_flip_search``): the kept fit, its fingers as they were and as a fist (SEARCH_FIST), turned by
#: every rotation of the search's fixed set (SEARCH_DIRECTIONS x SEARCH_ROLLS, taken in the hand's
#: own frame) at least SEARCH_SEPARATION_DEG from it; per finger start the FLIP_SCORED best-scored
#: get FLIP_GLOBAL_ITERS coarse LM iterations on the global DOFs alone, the FLIP_TRY best distinct
#: of those SEARCH_ALL_ITERS more on everything, and the best of these the finger search if within
#: TURN_KEEP of the kept fit. Fists turned over about an oblique axis (training seeds 7 and 11,
#: the rig's and other hands, natural poses 6 and 15: 87-168 deg off, no candidate of the search
#: within 46 deg): the pose's score alone ranks the right orientation 1st-82nd of the 140, two
#: global iterations 2nd-29th. The screening's iterations (at most 2 x FLIP_SCORED x
#: FLIP_GLOBAL_ITERS + FLIP_TRY x SEARCH_ALL_ITERS, at the coarsest level) are added to the
#: widening's budget, within ``max_iter``.
FLIP_SCORED, FLIP_GLOBAL_ITERS, FLIP_TRY = 64, 2, 3
#: The flip search's tries (within TURN_KEEP, best first) that get the finger search and the whole
#: refinement, each a widening attempt of its own, the later ones only while the fit looks lost.
FLIP_REFINE = 2
#: The widened search's further orientations (its step 2) get the finger search only when their
#: short coarse fit's objective is within ORIENT_KEEP times the kept fit's at the same stage.
ORIENT_KEEP = 2.0
#: The widened search keeps an attempt that no longer looks lost over a best that does when its
#: final objective is at most ACCEPT_MARGIN above the best's, and it stops at the first fit kept
#: that does not look lost (engine/solvers/lm/widen.py ``_takes``).
ACCEPT_MARGIN = 0.03
#: The widened search's polish (the finger search once more from its kept fit, one level below
#: full resolution) runs unless that fit's final objective per contour point is less than
#: POLISH_MARGIN above the noise floor (FLOOR_EXACT ...): issue 12's half-fist with its ring
#: finger hidden and wrong (DIP 40 deg off) is at 0.37 on exact masks, the truth at 0.07-0.11.
POLISH_MARGIN = 0.03
#: Hull mode (no masks): hull surface points used by the pull.
HULL_POINTS = 1500
#: The kept partial voxels put the hull's surface voxel centres about half a voxel outside the
#: true surface; the pull's zero is moved there so that it does not inflate the hand.
HULL_OFFSET_VOXELS = 0.5
#: Hull mode's schedule: two stages at full resolution, the pull's Cauchy scale wide then narrow
#: (in voxels, at least HULL_CAUCHY_MIN_MM: a fine hull's voxel is smaller than its phantom
#: volume), the push on every HULL_STRIDE-th vertex (the last stage on all), HULL_ITERS_REST
#: iterations per stage from rest and HULL_ITERS_TRACK with an init pose; the search scores on
#: every HULL_SEARCH_STRIDE-th vertex.
HULL_CAUCHY_VOXELS, HULL_CAUCHY_MIN_MM = (3.0, 1.5), (4.0, 2.0)
HULL_STRIDE, HULL_SEARCH_STRIDE = (2, 1), 4
HULL_ITERS_REST, HULL_ITERS_TRACK = (10, 10), (4, 6)
#: Scale bounds: hand lengths 0.75..1.3 of the rig's (142..246 mm for the 189 mm hand).
SCALE_BOUNDS = (0.75, 1.3)
#: Stop a stage when an accepted step lowers the cost by less than this fraction and no DOF
#: moved more than STOP_STEP (deg / mm).
STOP_REL, STOP_STEP = 1e-4, 0.02
#: Marquardt damping: every stage starts at LAMBDA_START (close to Gauss-Newton); an accepted step
#: divides it by LAMBDA_DOWN (not below LAMBDA_MIN), a rejected one multiplies it by LAMBDA_UP, a
#: damped matrix that is still not positive definite by LAMBDA_UP_SINGULAR, and past MAX_LAMBDA the
#: step is too small to matter and the stage stops.
LAMBDA_START, LAMBDA_DOWN, LAMBDA_UP, LAMBDA_MIN, MAX_LAMBDA = 1e-3, 3.0, 4.0, 1e-7, 1e7
LAMBDA_UP_SINGULAR = 10.0


class Stage(NamedTuple):
    """One stage of the schedule: pyramid factor, LM iterations, Cauchy scale of the pull rows
    (mm), push stride, model subset (MODEL_SUBSET) and Cauchy scale of the push rows (mm, 0: plain
    squares)."""

    factor: int
    iters: int
    cauchy: float
    stride: int
    subset: int
    cauchy_push: float


def silhouette_stage(factor: int, iters: int) -> Stage:
    """The silhouette mode's stage at a pyramid factor, from the per-factor tables (a factor they
    do not name: Cauchy 3 mm, every vertex, plain squares for the push)."""
    return Stage(
        factor,
        iters,
        CAUCHY_MM.get(factor, 3.0),
        VERTEX_STRIDE.get(factor, 1),
        MODEL_SUBSET.get(factor, 1),
        CAUCHY_PUSH_MM.get(factor, 0.0),
    )
