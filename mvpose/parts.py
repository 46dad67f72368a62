"""Body-part labels shared by the synthetic ground truth, the contour labelling and the recording.

Two levels:

* :data:`PARTS` -- fine parts, the values of a ground-truth part-label map (0 = background).
* :data:`LIMBS` -- the contour labels of the paper's graph labelling (Fig. 5): head, torso,
  the two arms and the two legs, and the two hands (labelled from skin). Each fine part belongs
  to one limb (:data:`PART_LIMB`), and each bone of the skeleton is fitted against the two
  boundary sides of one limb (:data:`BONE_LIMB`).

Ids are stable: they are stored in PNGs and recordings.
"""
from __future__ import annotations

#: Fine body parts (ground-truth label maps). id -> name. 0 is background.
PARTS: dict[int, str] = {
    0: "background",
    1: "head",
    2: "neck",
    3: "torso",
    4: "left_upper_arm",
    5: "left_forearm",
    6: "left_hand",
    7: "right_upper_arm",
    8: "right_forearm",
    9: "right_hand",
    10: "left_thigh",
    11: "left_shin",
    12: "left_foot",
    13: "right_thigh",
    14: "right_shin",
    15: "right_foot",
    16: "hair",
}
PART_ID: dict[str, int] = {v: k for k, v in PARTS.items()}

#: Contour labels (limbs). id -> name. 0 means "unlabelled".
LIMBS: dict[int, str] = {
    0: "unlabelled",
    1: "head",
    2: "torso",
    3: "left_arm",
    4: "right_arm",
    5: "left_leg",
    6: "right_leg",
    7: "left_hand",
    8: "right_hand",
}
LIMB_ID: dict[str, int] = {v: k for k, v in LIMBS.items()}

#: Which limb each fine part belongs to.
PART_LIMB: dict[str, str] = {
    "background": "unlabelled",
    "head": "head",
    "neck": "head",
    "hair": "head",
    "torso": "torso",
    "left_upper_arm": "left_arm",
    "left_forearm": "left_arm",
    "left_hand": "left_hand",
    "right_upper_arm": "right_arm",
    "right_forearm": "right_arm",
    "right_hand": "right_hand",
    "left_thigh": "left_leg",
    "left_shin": "left_leg",
    "left_foot": "left_leg",
    "right_thigh": "right_leg",
    "right_shin": "right_leg",
    "right_foot": "right_leg",
}

#: The limb whose two boundary sides each bone is fitted against (bones not listed lie inside
#: another limb and carry no objective of their own: hips, clavicles).
BONE_LIMB: dict[str, str] = {
    "torso": "torso",
    "head": "head",
    "left_upper_arm": "left_arm",
    "left_forearm": "left_arm",
    "right_upper_arm": "right_arm",
    "right_forearm": "right_arm",
    "left_thigh": "left_leg",
    "left_shin": "left_leg",
    "right_thigh": "right_leg",
    "right_shin": "right_leg",
}

#: Fixed display colours (RGB) per limb; fine parts take their limb's colour, a bit varied.
LIMB_COLORS: dict[str, tuple[int, int, int]] = {
    "unlabelled": (128, 128, 128),
    "head": (255, 200, 0),
    "torso": (0, 200, 120),
    "left_arm": (0, 140, 255),
    "right_arm": (255, 60, 60),
    "left_leg": (120, 80, 255),
    "right_leg": (255, 120, 200),
    "left_hand": (0, 220, 255),
    "right_hand": (255, 160, 60),
}


def part_color(name: str) -> tuple[int, int, int]:
    """Display colour of a fine part: its limb's colour, darker for the distal parts."""
    base = LIMB_COLORS[PART_LIMB[name]]
    shade = {"neck": 0.8, "hair": 0.6, "left_forearm": 0.75, "right_forearm": 0.75, "left_shin": 0.75,
             "right_shin": 0.75, "left_foot": 0.55, "right_foot": 0.55, "background": 0.0}.get(name, 1.0)
    return tuple(int(c * shade) for c in base)  # type: ignore[return-value]
