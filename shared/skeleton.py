"""The canonical skeleton (Kinect v1, 20 joints) and the mappings of other skeletons onto it."""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from shared.errors import SkeletonError

# Kinect v1 order (NUI_SKELETON_POSITION_INDEX). The paper's eq. (26) indexes it from 1: n = (5, 6, 7, 9, 10, 11).
JOINTS: tuple[str, ...] = (
    "HipCenter", "Spine", "ShoulderCenter", "Head",
    "ShoulderLeft", "ElbowLeft", "WristLeft", "HandLeft",
    "ShoulderRight", "ElbowRight", "WristRight", "HandRight",
    "HipLeft", "KneeLeft", "AnkleLeft", "FootLeft",
    "HipRight", "KneeRight", "AnkleRight", "FootRight",
)  # fmt: skip
NUM_JOINTS = len(JOINTS)
INDEX: dict[str, int] = {name: i for i, name in enumerate(JOINTS)}

# The chains of eq. (26): shoulder -> elbow -> wrist -> hand, left then right.
ARM_CHAINS: tuple[tuple[int, int, int, int], ...] = (
    (INDEX["ShoulderLeft"], INDEX["ElbowLeft"], INDEX["WristLeft"], INDEX["HandLeft"]),
    (INDEX["ShoulderRight"], INDEX["ElbowRight"], INDEX["WristRight"], INDEX["HandRight"]),
)
# Joints the gesture features cannot do without (the hand tip can be synthesized, see `place_hand_tips`).
REQUIRED: tuple[str, ...] = (
    "ShoulderLeft", "ElbowLeft", "WristLeft", "ShoulderRight", "ElbowRight", "WristRight",
)  # fmt: skip
# Joints the features take from a source once its torso is filled in (`fill_torso`: the hip centre from both hips):
# the arms' chains without the synthesizable hand tips, and the hip centre for the torso frame's spine direction.
FEATURE_JOINTS: tuple[str, ...] = (*REQUIRED, "HipCenter")
# Left/right swap used by mirroring.
MIRROR_PERMUTATION: np.ndarray = np.array(
    [INDEX[n.replace("Left", "@").replace("Right", "Left").replace("@", "Right")] for n in JOINTS]
)

# A joint's tracking state as the Kinect SDKs give it (in their files and on the tracker key): 0 is not tracked.
NOT_TRACKED = 0

# Names in other skeleton conventions, per canonical joint, first match wins (case-insensitive).
ALIASES: Mapping[str, Mapping[str, tuple[str, ...]]] = {
    "bandai": {
        "HipCenter": ("Hips",), "Spine": ("Spine",), "ShoulderCenter": ("Neck",), "Head": ("Head",),
        "ShoulderLeft": ("UpperArm_L",), "ElbowLeft": ("LowerArm_L",), "WristLeft": ("Hand_L",),
        "ShoulderRight": ("UpperArm_R",), "ElbowRight": ("LowerArm_R",), "WristRight": ("Hand_R",),
        "HipLeft": ("UpperLeg_L",), "KneeLeft": ("LowerLeg_L",), "AnkleLeft": ("Foot_L",), "FootLeft": ("Toes_L",),
        "HipRight": ("UpperLeg_R",), "KneeRight": ("LowerLeg_R",), "AnkleRight": ("Foot_R",), "FootRight": ("Toes_R",),
    },
    "cmu": {
        "HipCenter": ("Hips",), "Spine": ("Spine", "LowerBack"), "ShoulderCenter": ("Neck",), "Head": ("Head",),
        "ShoulderLeft": ("LeftArm",), "ElbowLeft": ("LeftForeArm",), "WristLeft": ("LeftHand",),
        "HandLeft": ("LeftHandIndex1", "LeftFingerBase", "LeftHandMiddle1"),
        "ShoulderRight": ("RightArm",), "ElbowRight": ("RightForeArm",), "WristRight": ("RightHand",),
        "HandRight": ("RightHandIndex1", "RightFingerBase", "RightHandMiddle1"),
        "HipLeft": ("LeftUpLeg",), "KneeLeft": ("LeftLeg",), "AnkleLeft": ("LeftFoot",), "FootLeft": ("LeftToeBase",),
        "HipRight": ("RightUpLeg",), "KneeRight": ("RightLeg",), "AnkleRight": ("RightFoot",),
        "FootRight": ("RightToeBase",),
    },
    # the classic Biovision BVH names (many mocap exports and academic datasets): the shoulder joint is
    # "LeftShoulder", after a "LeftCollar" (in the CMU and Mixamo names "LeftShoulder" is the collar bone, and the
    # shoulder joint is "LeftArm": the convention that maps the most joints wins, so the two are told apart)
    "biovision": {
        "HipCenter": ("Hips", "Hip", "Pelvis"), "Spine": ("Spine", "Chest", "Spine1"), "ShoulderCenter": ("Neck",),
        "Head": ("Head",),
        **{f"{part}{side}": tuple(f"{side}{n}" for n in names)
           for side in ("Left", "Right") for part, names in (("Shoulder", ("Shoulder",)), ("Elbow", ("Elbow",)),
                                                             ("Wrist", ("Wrist",)), ("Hand", ("Hand", "Fingers")),
                                                             ("Hip", ("Hip",)), ("Knee", ("Knee",)),
                                                             ("Ankle", ("Ankle",)), ("Foot", ("Toe", "Toes")))},
    },
    # DAZ / Poser names, as Second Life's and many character packs' BVH animations have them
    "daz": {
        "HipCenter": ("hip",), "Spine": ("abdomen", "abdomenLower"), "ShoulderCenter": ("neck", "neckLower"),
        "Head": ("head",),
        **{f"{part}{side}": tuple(f"{side[0].lower()}{n}" for n in names)
           for side in ("Left", "Right") for part, names in (("Shoulder", ("Shldr", "ShldrBend")),
                                                             ("Elbow", ("ForeArm", "ForearmBend")),
                                                             ("Wrist", ("Hand",)), ("Hip", ("Thigh", "ThighBend")),
                                                             ("Knee", ("Shin",)), ("Ankle", ("Foot",)),
                                                             ("Foot", ("Toe",)))},
    },
    # 3ds Max's Biped ("Bip01 L UpperArm", its "Bip01 " dropped by `bare_joint_name`), as game mocap packs have it
    "biped": {
        "HipCenter": ("Pelvis",), "Spine": ("Spine", "Spine1"), "ShoulderCenter": ("Neck",), "Head": ("Head",),
        **{f"{part}{side}": tuple(f"{side[0]} {n}" for n in names)
           for side in ("Left", "Right") for part, names in (("Shoulder", ("UpperArm",)), ("Elbow", ("Forearm",)),
                                                             ("Wrist", ("Hand",)), ("Hand", ("Finger2", "Finger1")),
                                                             ("Hip", ("Thigh",)), ("Knee", ("Calf",)),
                                                             ("Ankle", ("Foot",)), ("Foot", ("Toe0",)))},
    },
    "kinect_v2": {
        "HipCenter": ("SpineBase",), "Spine": ("SpineMid",), "ShoulderCenter": ("SpineShoulder",), "Head": ("Head",),
        **{name: (name,) for name in JOINTS[4:12]},
        **{name: (name,) for name in JOINTS[12:]},
    },
    "kinect_v1": {name: (name,) for name in JOINTS},
    # the Azure Kinect Body Tracking SDK's 32 joints (in millimetres, y down: the features are in the torso's frame,
    # so neither matters)
    "azure_kinect": {
        "HipCenter": ("PELVIS",), "Spine": ("SPINE_NAVEL",), "ShoulderCenter": ("NECK",), "Head": ("HEAD",),
        **{f"{part}{side}": (f"{part.upper()}_{side.upper()}",)
           for side in ("Left", "Right") for part in ("Shoulder", "Elbow", "Wrist", "Hand", "Hip", "Knee", "Ankle",
                                                      "Foot")},
    },
    # MediaPipe Pose's 33 landmarks by their names (its world landmarks: metres, y down); the hand is the index
    # finger's knuckle, the torso's middle joints come from the shoulders and hips
    "mediapipe": {
        "Head": ("nose",),
        **{f"{part}{side}": (f"{side.lower()}_{name}",)
           for side in ("Left", "Right") for part, name in (("Shoulder", "shoulder"), ("Elbow", "elbow"),
                                                            ("Wrist", "wrist"), ("Hand", "index"), ("Hip", "hip"),
                                                            ("Knee", "knee"), ("Ankle", "ankle"),
                                                            ("Foot", "foot_index"))},
    },
}  # fmt: skip

# MediaPipe Pose's landmark names in its order (33), and the Azure Kinect's joint names in its SDK order (32).
MEDIAPIPE_POSE_JOINTS: tuple[str, ...] = (
    "nose", "left_eye_inner", "left_eye", "left_eye_outer", "right_eye_inner", "right_eye", "right_eye_outer",
    "left_ear", "right_ear", "mouth_left", "mouth_right", "left_shoulder", "right_shoulder", "left_elbow",
    "right_elbow", "left_wrist", "right_wrist", "left_pinky", "right_pinky", "left_index", "right_index",
    "left_thumb", "right_thumb", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle",
    "left_heel", "right_heel", "left_foot_index", "right_foot_index",
)  # fmt: skip
AZURE_KINECT_JOINTS: tuple[str, ...] = (
    "PELVIS", "SPINE_NAVEL", "SPINE_CHEST", "NECK", "CLAVICLE_LEFT", "SHOULDER_LEFT", "ELBOW_LEFT", "WRIST_LEFT",
    "HAND_LEFT", "HANDTIP_LEFT", "THUMB_LEFT", "CLAVICLE_RIGHT", "SHOULDER_RIGHT", "ELBOW_RIGHT", "WRIST_RIGHT",
    "HAND_RIGHT", "HANDTIP_RIGHT", "THUMB_RIGHT", "HIP_LEFT", "KNEE_LEFT", "ANKLE_LEFT", "FOOT_LEFT", "HIP_RIGHT",
    "KNEE_RIGHT", "ANKLE_RIGHT", "FOOT_RIGHT", "HEAD", "NOSE", "EYE_LEFT", "EAR_LEFT", "EYE_RIGHT", "EAR_RIGHT",
)  # fmt: skip

# Kinect v2 (25 joints) in its SDK order, and MSRC-12's order (the Kinect v1 order).
KINECT_V2_JOINTS: tuple[str, ...] = (
    "SpineBase", "SpineMid", "Neck", "Head", "ShoulderLeft", "ElbowLeft", "WristLeft", "HandLeft",
    "ShoulderRight", "ElbowRight", "WristRight", "HandRight", "HipLeft", "KneeLeft", "AnkleLeft", "FootLeft",
    "HipRight", "KneeRight", "AnkleRight", "FootRight", "SpineShoulder", "HandTipLeft", "ThumbLeft",
    "HandTipRight", "ThumbRight",
)  # fmt: skip
MSRC12_JOINTS: tuple[str, ...] = JOINTS


@dataclass(frozen=True)
class JointMapping:
    """Which source joint feeds each canonical joint."""

    convention: str
    source_index: dict[str, int]  # canonical name -> index into the source's joint list

    @property
    def missing(self) -> list[str]:
        """Canonical joints with no source."""
        return [n for n in JOINTS if n not in self.source_index]

    @property
    def mapped(self) -> list[str]:
        """Canonical joints with a source."""
        return [n for n in JOINTS if n in self.source_index]


_PREFIX = re.compile(r"^(?:.*[:|])?(?:mixamorig\d*_|bip0*1[ _])?", re.IGNORECASE)


def bare_joint_name(name: str) -> str:
    """A joint's name without the namespace or path an exporter puts before it: Mixamo's "mixamorig:LeftArm" (or
    "mixamorig_LeftArm", as some tools rewrite it), Maya's "|root|Character1:LeftArm" -> "LeftArm"; 3ds Max's
    "Bip01 L UpperArm" -> "L UpperArm"."""
    return _PREFIX.sub("", name.strip())


def map_joint_names(names: Iterable[str], convention: str | None = None) -> JointMapping:
    """Map a source skeleton's joint names onto the canonical layout.

    Args:
        names: the source joint names, in the order of the source's arrays.
        convention: one of `ALIASES`; None picks the one that maps the most joints.
    """
    names = list(names)
    lower: dict[str, int] = {}
    for i, n in enumerate(names):
        lower.setdefault(bare_joint_name(n).lower(), i)  # the first of two joints of one name
    if convention is not None and convention not in ALIASES:
        raise SkeletonError(f"unknown skeleton convention {convention!r}; known: {sorted(ALIASES)}")
    best: JointMapping | None = None
    for conv in [convention] if convention else list(ALIASES):
        assert conv is not None
        found: dict[str, int] = {}
        for canonical, candidates in ALIASES[conv].items():
            for cand in candidates:
                if cand.lower() in lower:
                    found[canonical] = lower[cand.lower()]
                    break
        if best is None or len(found) > len(best.source_index):
            best = JointMapping(conv, found)
    assert best is not None
    return best


def require_joints(mapping: JointMapping, required: Iterable[str] = REQUIRED) -> None:
    """Raise `SkeletonError` naming the joints the features need and the source lacks."""
    missing = [n for n in required if n not in mapping.source_index]
    if missing:
        raise SkeletonError(
            f"skeleton lacks joints the gesture features need: {missing} "
            f"(matched as {mapping.convention!r}: {mapping.mapped})"
        )


def to_canonical(points: np.ndarray, mapping: JointMapping) -> np.ndarray:
    """Gather source points (T, J_src, 3) into canonical order (T, 20, 3); unmapped joints are NaN."""
    assert points.ndim == 3 and points.shape[2] == 3, f"expected (T, J, 3), got {points.shape}"
    out = np.full((points.shape[0], NUM_JOINTS, 3), np.nan, dtype=np.float64)
    for name, src in mapping.source_index.items():
        out[:, INDEX[name]] = points[:, src]
    return out


def place_hand_tips(joints: np.ndarray, hand_length_m: float = 0.07) -> np.ndarray:
    """Fill missing hand tips (NaN) along the forearm direction, `hand_length_m` past the wrist.

    Also used when the source hand joint coincides with the wrist (a zero-length end site).
    """
    out = joints.copy()
    for _, elbow, wrist, hand in ARM_CHAINS:
        forearm = out[:, wrist] - out[:, elbow]  # (T, 3)
        unit = forearm / np.maximum(np.linalg.norm(forearm, axis=-1, keepdims=True), 1e-9)
        tip = out[:, wrist] + hand_length_m * unit
        bad = ~np.isfinite(out[:, hand]).all(axis=-1) | (np.linalg.norm(out[:, hand] - out[:, wrist], axis=-1) < 1e-3)
        out[bad, hand] = tip[bad]
    return out


def fill_torso(joints: np.ndarray) -> np.ndarray:
    """Fill missing torso joints from the shoulders and hips where a source lacks them."""
    out = joints.copy()
    sc, hc, sp = INDEX["ShoulderCenter"], INDEX["HipCenter"], INDEX["Spine"]
    shoulder_mid = 0.5 * (out[:, INDEX["ShoulderLeft"]] + out[:, INDEX["ShoulderRight"]])
    missing_sc = ~np.isfinite(out[:, sc]).all(axis=-1)
    out[missing_sc, sc] = shoulder_mid[missing_sc]
    hips = 0.5 * (out[:, INDEX["HipLeft"]] + out[:, INDEX["HipRight"]])
    missing_hc = ~np.isfinite(out[:, hc]).all(axis=-1)
    out[missing_hc, hc] = hips[missing_hc]
    missing_sp = ~np.isfinite(out[:, sp]).all(axis=-1)
    out[missing_sp, sp] = 0.5 * (out[missing_sp, hc] + out[missing_sp, sc])
    return out
