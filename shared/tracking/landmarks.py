"""MediaPipe's landmarks as the project's inputs: the 33 pose world landmarks as the canonical 20-joint skeleton, the
face mesh as the 68-point layout the face encoder takes, and the head's yaw and pitch. Pure numpy: the arrays a tracker
gives in, arrays out (no MediaPipe types, no clock)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shared.skeleton import INDEX, NUM_JOINTS

# MediaPipe Pose's 33 landmarks, the ones used here (the person's left and right, not the image's).
NOSE, EAR_L, EAR_R = 0, 7, 8
SHOULDER_L, SHOULDER_R, ELBOW_L, ELBOW_R, WRIST_L, WRIST_R = 11, 12, 13, 14, 15, 16
PINKY_L, PINKY_R, INDEX_L, INDEX_R = 17, 18, 19, 20
HIP_L, HIP_R, KNEE_L, KNEE_R, ANKLE_L, ANKLE_R, FOOT_L, FOOT_R = 23, 24, 25, 26, 27, 28, 31, 32
NUM_POSE = 33
# Canonical joint <- pose landmark, where one landmark is the joint (the rest are built in `skeleton_from_pose`).
POSE_JOINTS: dict[str, int] = {
    "ShoulderLeft": SHOULDER_L, "ElbowLeft": ELBOW_L, "WristLeft": WRIST_L,
    "ShoulderRight": SHOULDER_R, "ElbowRight": ELBOW_R, "WristRight": WRIST_R,
    "HipLeft": HIP_L, "KneeLeft": KNEE_L, "AnkleLeft": ANKLE_L, "FootLeft": FOOT_L,
    "HipRight": HIP_R, "KneeRight": KNEE_R, "AnkleRight": ANKLE_R, "FootRight": FOOT_R,
}  # fmt: skip
# A hand landmark model's 21 points: the wrist and the middle finger's knuckle give the hand's direction.
HAND_WRIST, HAND_MIDDLE_MCP = 0, 9

# The 68-point layout (iBUG 300-W / dlib / OpenFace) from the 468-point face mesh: jaw (0-16, from the person's right),
# brows (17-26), nose (27-35), eyes (36-47, the person's right eye first), mouth (48-67).
MESH_TO_68: tuple[int, ...] = (
    127, 234, 93, 132, 58, 172, 136, 149, 152, 378, 365, 397, 288, 361, 323, 454, 356,
    70, 63, 105, 66, 107, 336, 296, 334, 293, 300,
    168, 197, 5, 4, 98, 97, 2, 326, 327,
    33, 160, 158, 133, 153, 144, 362, 385, 387, 263, 373, 380,
    61, 40, 37, 0, 267, 270, 291, 321, 314, 17, 84, 91,
    78, 82, 13, 312, 308, 317, 14, 87,
)  # fmt: skip
# Mesh points that span the face's own axes: the outer eye corners (right, left), the forehead and the chin.
MESH_EYE_R, MESH_EYE_L, MESH_FOREHEAD, MESH_CHIN = 33, 263, 10, 152

# MediaPipe's world and image axes are a camera's: x right, y down, z away. The project's skeletons are y up; turning
# 180 degrees about x keeps the frame right-handed (x right, y up, z towards the camera).
CAMERA_TO_Y_UP = np.diag([1.0, -1.0, -1.0])


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def skeleton_from_pose(world: np.ndarray, hand_dirs: tuple[np.ndarray | None, np.ndarray | None] = (None, None),
                       min_visibility: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """The canonical skeleton (20, 3) [m, y up] of one frame of pose world landmarks, and which joints are seen (20,).

    Args:
        world: MediaPipe's pose world landmarks (33, 4): x, y, z [m, hip-centred, camera axes] and visibility [0, 1].
        hand_dirs: the direction wrist -> hand of each hand (left, right) in camera axes, from a hand landmark model;
            None takes the direction to the pose's own knuckle points.
        min_visibility: a joint whose landmark is less visible than this is not seen (the hips excepted: a seated
            operator's are hidden by the desk, and MediaPipe's estimate of them still gives the spine's direction).

    Unseen joints keep their estimate; the caller decides how long to trust it (`SkeletonTracker`).
    """
    assert world.shape == (NUM_POSE, 4), f"expected pose world landmarks (33, 4), got {world.shape}"
    xyz = world[:, :3] @ CAMERA_TO_Y_UP  # (33, 3), the matrix is its own transpose
    vis = world[:, 3]
    joints = np.full((NUM_JOINTS, 3), np.nan)
    seen = np.zeros(NUM_JOINTS, dtype=bool)
    for name, i in POSE_JOINTS.items():
        joints[INDEX[name]] = xyz[i]
        seen[INDEX[name]] = vis[i] >= min_visibility
    for side, (wrist, pinky, index, hand_dir) in {
        "Left": (WRIST_L, PINKY_L, INDEX_L, hand_dirs[0]),
        "Right": (WRIST_R, PINKY_R, INDEX_R, hand_dirs[1]),
    }.items():
        knuckles = 0.5 * (xyz[pinky] + xyz[index])
        length = float(np.linalg.norm(knuckles - xyz[wrist]))
        direction = knuckles - xyz[wrist] if hand_dir is None else np.asarray(hand_dir) @ CAMERA_TO_Y_UP
        joints[INDEX[f"Hand{side}"]] = xyz[wrist] + max(length, 0.05) * _unit(direction)
        seen[INDEX[f"Hand{side}"]] = min(vis[wrist], vis[pinky], vis[index]) >= min_visibility
    hips = 0.5 * (xyz[HIP_L] + xyz[HIP_R])
    shoulders = 0.5 * (xyz[SHOULDER_L] + xyz[SHOULDER_R])
    joints[INDEX["HipCenter"]] = hips
    joints[INDEX["ShoulderCenter"]] = shoulders
    joints[INDEX["Spine"]] = hips + 0.6 * (shoulders - hips)
    joints[INDEX["Head"]] = 0.5 * (xyz[EAR_L] + xyz[EAR_R])
    seen[INDEX["ShoulderCenter"]] = min(vis[SHOULDER_L], vis[SHOULDER_R]) >= min_visibility
    seen[INDEX["Head"]] = min(vis[EAR_L], vis[EAR_R], vis[NOSE]) >= min_visibility
    seen[[INDEX["HipCenter"], INDEX["Spine"], INDEX["HipLeft"], INDEX["HipRight"]]] = True
    return joints, seen


def hand_direction(hand: np.ndarray, width: int, height: int) -> np.ndarray:
    """The wrist -> middle knuckle direction (3,) in camera axes of a hand model's 21 normalized landmarks (21, 3)."""
    assert hand.shape == (21, 3), f"expected hand landmarks (21, 3), got {hand.shape}"
    scale = np.array([width, height, width], dtype=np.float64)  # z is given on the scale of x
    return _unit((hand[HAND_MIDDLE_MCP] - hand[HAND_WRIST]) * scale)


def face_68(mesh: np.ndarray, width: int, height: int) -> np.ndarray:
    """The 68 face landmarks (68, 2) [pixels, image axes] of a face mesh's normalized landmarks (468 or 478, 3)."""
    assert mesh.ndim == 2 and mesh.shape[0] >= 468, f"expected a face mesh (468+, 3), got {mesh.shape}"
    return mesh[list(MESH_TO_68), :2] * np.array([width, height], dtype=np.float64)


def face_forward(mesh: np.ndarray, width: int, height: int) -> np.ndarray:
    """The direction the face looks (3,), unit, in camera axes, from the eye corners, forehead and chin of a mesh."""
    p = mesh[:, :3] * np.array([width, height, width], dtype=np.float64)
    to_left = p[MESH_EYE_L] - p[MESH_EYE_R]  # the person's right eye -> left eye
    up = p[MESH_FOREHEAD] - p[MESH_CHIN]
    return _unit(np.cross(to_left, up))  # left x up = forward in a right-handed frame


def pose_head_forward(world: np.ndarray) -> np.ndarray:
    """The direction the head looks (3,), unit, in camera axes, from the pose's nose and ears (when no face is seen)."""
    ears = 0.5 * (world[EAR_L, :3] + world[EAR_R, :3])
    across = _unit(world[EAR_L, :3] - world[EAR_R, :3])
    f = world[NOSE, :3] - ears
    return _unit(f - np.dot(f, across) * across)


def head_angles(forward_camera: np.ndarray, torso_axes_camera: np.ndarray) -> tuple[float, float]:
    """The head's yaw and pitch [rad] relative to the torso: yaw > 0 turns to the person's left, pitch > 0 looks down.

    Args:
        forward_camera: where the face looks (3,), camera axes.
        torso_axes_camera: the torso's x right, y up, z forward unit axes as rows (3, 3), camera axes.
    """
    x, y, z = torso_axes_camera @ forward_camera  # in the torso frame: x right, y up, z forward
    return float(np.arctan2(-x, z)), float(np.arctan2(-y, np.hypot(x, z)))


def torso_axes_camera(world: np.ndarray) -> np.ndarray:
    """The torso frame's axes (3, 3) as rows, in camera axes: x right (the person's), y up (the spine), z forward."""
    x = _unit(world[SHOULDER_R, :3] - world[SHOULDER_L, :3])
    up = 0.5 * (world[SHOULDER_L, :3] + world[SHOULDER_R, :3]) - 0.5 * (world[HIP_L, :3] + world[HIP_R, :3])
    y = _unit(up - np.dot(up, x) * x)
    return np.stack([x, y, np.cross(y, x)])


@dataclass(frozen=True)
class Landmarks:
    """One image's tracker output in MediaPipe's conventions, as plain arrays (None where nothing was found)."""

    width: int  # the image the tracker saw [pixels]
    height: int
    pose_world: np.ndarray | None = None  # (33, 4) x, y, z [m, hip-centred, camera axes], visibility
    pose_image: np.ndarray | None = None  # (33, 4) x, y normalized to the image, z, visibility
    face: np.ndarray | None = None  # (468 or 478, 3) normalized x, y and z (on the scale of x)
    hand_left: np.ndarray | None = None  # (21, 3) normalized, the person's left hand
    hand_right: np.ndarray | None = None
