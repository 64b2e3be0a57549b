import numpy as np
import pytest

from shared.errors import SkeletonError
from shared.skeleton import (
    INDEX,
    JOINTS,
    KINECT_V2_JOINTS,
    MIRROR_PERMUTATION,
    map_joint_names,
    place_hand_tips,
    require_joints,
    to_canonical,
)

CMU = ["Hips", "LHipJoint", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "RHipJoint", "RightUpLeg", "RightLeg",
       "RightFoot", "RightToeBase", "LowerBack", "Spine", "Spine1", "Neck", "Neck1", "Head", "LeftShoulder", "LeftArm",
       "LeftForeArm", "LeftHand", "LeftFingerBase", "LeftHandIndex1", "LThumb", "RightShoulder", "RightArm",
       "RightForeArm", "RightHand", "RightFingerBase", "RightHandIndex1", "RThumb"]
BANDAI = ["joint_Root", "Hips", "Spine", "Chest", "Neck", "Head", "Shoulder_L", "UpperArm_L", "LowerArm_L", "Hand_L",
          "Shoulder_R", "UpperArm_R", "LowerArm_R", "Hand_R", "UpperLeg_L", "LowerLeg_L", "Foot_L", "Toes_L",
          "UpperLeg_R", "LowerLeg_R", "Foot_R", "Toes_R"]


def test_twenty_kinect_v1_joints_in_sdk_order():
    assert len(JOINTS) == 20
    # eq. (26) indexes from 1: n = (5, 6, 7, 9, 10, 11) are the shoulders, elbows and wrists
    assert [JOINTS[n - 1] for n in (5, 6, 7, 9, 10, 11)] == [
        "ShoulderLeft", "ElbowLeft", "WristLeft", "ShoulderRight", "ElbowRight", "WristRight"]


def test_cmu_names_map_with_hand_bones():
    m = map_joint_names(CMU)
    assert m.convention == "cmu"
    assert m.missing == []
    assert CMU[m.source_index["ShoulderLeft"]] == "LeftArm"
    assert CMU[m.source_index["HandRight"]] == "RightHandIndex1"


def test_bandai_names_map_without_hands():
    m = map_joint_names(BANDAI)
    assert m.convention == "bandai"
    assert m.missing == ["HandLeft", "HandRight"]
    assert BANDAI[m.source_index["ElbowLeft"]] == "LowerArm_L"


def test_kinect_v2_maps_spine_shoulder_to_shoulder_center():
    m = map_joint_names(KINECT_V2_JOINTS)
    assert m.convention == "kinect_v2"
    assert KINECT_V2_JOINTS[m.source_index["ShoulderCenter"]] == "SpineShoulder"
    assert m.missing == []


def test_missing_joints_are_named():
    m = map_joint_names(["Hips", "Spine", "Head", "LeftArm", "LeftForeArm"])
    with pytest.raises(SkeletonError, match=r"lacks joints the gesture features need: \['WristLeft', 'ShoulderRight'"):
        require_joints(m)


def test_hand_tips_placed_along_forearm():
    pts = np.zeros((1, 3, 3))
    pts[0, 1] = [0.3, 0.0, 0.0]  # elbow
    pts[0, 2] = [0.3, -0.25, 0.0]  # wrist
    m = map_joint_names(["LeftArm", "LeftForeArm", "LeftHand"], "cmu")
    canon = place_hand_tips(to_canonical(pts, m), hand_length_m=0.07)
    np.testing.assert_allclose(canon[0, INDEX["HandLeft"]], [0.3, -0.32, 0.0])


def test_mirror_permutation_swaps_sides():
    assert JOINTS[MIRROR_PERMUTATION[INDEX["WristLeft"]]] == "WristRight"
    assert JOINTS[MIRROR_PERMUTATION[INDEX["Head"]]] == "Head"
    assert sorted(MIRROR_PERMUTATION) == list(range(20))
