<!-- PLBM bot: an anthropomorphic upper-body telepresence robot. Seated torso on a pedestal, a 2-DOF neck with a
     screen-like head, two 5-DOF arms (shoulder pitch, roll, yaw; elbow; wrist). Limb lengths match
     shared.features.DEFAULT_GEOMETRY: shoulders 0.36 m apart, upper arm 0.28 m, forearm 0.25 m, hand 0.07 m.
     World: x forward, y the robot's left, z up; the shoulder centre is at (0, 0, 1.25). -->
<mujoco model="plbm_bot">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast"/>

  <default>
    <default class="plbm">
      <joint damping="2.0" armature="0.01" frictionloss="0.05"/>
      <position kp="60" kv="4" forcerange="-40 40"/>
      <geom contype="1" conaffinity="1" friction="0.8 0.02 0.01" solref="0.01 1"/>
      <default class="link">
        <geom type="capsule" rgba="0.82 0.84 0.88 1"/>
      </default>
      <default class="shell">
        <geom type="box" rgba="0.25 0.45 0.75 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base" pos="0 0 0" childclass="plbm">
      <geom name="pedestal" class="shell" type="cylinder" size="0.14 0.35" pos="0 0 0.35" rgba="0.3 0.3 0.32 1"/>
      <body name="torso" pos="0 0 0.7">
        <geom name="torso" class="shell" size="0.10 0.12 0.26" pos="-0.02 0 0.29"/>
        <body name="neck" pos="0 0 0.6" gravcomp="1">
          <joint name="neck_yaw" axis="0 0 1" range="-1.2 1.2"/>
          <joint name="neck_pitch" axis="0 1 0" range="-0.5 0.6"/>
          <geom name="neck" class="link" size="0.03" fromto="0 0 0 0 0 0.08"/>
          <body name="head" pos="0 0 0.16" gravcomp="1">
            <geom name="head" class="shell" size="0.07 0.11 0.09" rgba="0.15 0.15 0.18 1"/>
            <geom name="screen" type="box" size="0.002 0.09 0.065" pos="0.071 0 0" rgba="0.2 0.8 0.9 1"
                  contype="0" conaffinity="0"/>
          </body>
        </body>
        <body name="upper_arm_l" pos="0 0.18 0.55" gravcomp="1">
          <joint name="shoulder_pitch_l" axis="0 1 0" range="-3.0 1.0"/>
          <joint name="shoulder_roll_l" axis="1 0 0" range="-0.8 2.8"/>
          <joint name="shoulder_yaw_l" axis="0 0 1" range="-2.8 2.8"/>
          <geom name="upper_arm_l" class="link" size="0.035" fromto="0 0 -0.03 0 0 -0.25"/>
          <body name="forearm_l" pos="0 0 -0.28" gravcomp="1">
            <joint name="elbow_l" axis="0 -1 0" range="0 2.6"/>
            <geom name="forearm_l" class="link" size="0.03" fromto="0 0 -0.03 0 0 -0.22"/>
            <body name="hand_l" pos="0 0 -0.25" gravcomp="1">
              <joint name="wrist_l" axis="0 -1 0" range="-1.2 1.2"/>
              <geom name="hand_l" class="link" size="0.028" fromto="0 0 -0.01 0 0 -0.06" rgba="0.95 0.8 0.6 1"/>
              <site name="hand_tip_l" pos="0 0 -0.07"/>
            </body>
          </body>
        </body>
        <body name="upper_arm_r" pos="0 -0.18 0.55" gravcomp="1">
          <joint name="shoulder_pitch_r" axis="0 1 0" range="-3.0 1.0"/>
          <joint name="shoulder_roll_r" axis="1 0 0" range="-2.8 0.8"/>
          <joint name="shoulder_yaw_r" axis="0 0 1" range="-2.8 2.8"/>
          <geom name="upper_arm_r" class="link" size="0.035" fromto="0 0 -0.03 0 0 -0.25"/>
          <body name="forearm_r" pos="0 0 -0.28" gravcomp="1">
            <joint name="elbow_r" axis="0 -1 0" range="0 2.6"/>
            <geom name="forearm_r" class="link" size="0.03" fromto="0 0 -0.03 0 0 -0.22"/>
            <body name="hand_r" pos="0 0 -0.25" gravcomp="1">
              <joint name="wrist_r" axis="0 -1 0" range="-1.2 1.2"/>
              <geom name="hand_r" class="link" size="0.028" fromto="0 0 -0.01 0 0 -0.06" rgba="0.95 0.8 0.6 1"/>
              <site name="hand_tip_r" pos="0 0 -0.07"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <contact>
    <exclude body1="torso" body2="upper_arm_l"/>
    <exclude body1="torso" body2="upper_arm_r"/>
    <exclude body1="torso" body2="neck"/>
    <exclude body1="upper_arm_l" body2="forearm_l"/>
    <exclude body1="upper_arm_r" body2="forearm_r"/>
    <exclude body1="forearm_l" body2="hand_l"/>
    <exclude body1="forearm_r" body2="hand_r"/>
    <exclude body1="neck" body2="head"/>
    <exclude body1="base" body2="torso"/>
  </contact>

  <actuator>
    <position class="plbm" name="neck_yaw" joint="neck_yaw" ctrlrange="-1.2 1.2"/>
    <position class="plbm" name="neck_pitch" joint="neck_pitch" ctrlrange="-0.5 0.6"/>
    <position class="plbm" name="shoulder_pitch_l" joint="shoulder_pitch_l" ctrlrange="-3.0 1.0"/>
    <position class="plbm" name="shoulder_roll_l" joint="shoulder_roll_l" ctrlrange="-0.8 2.8"/>
    <position class="plbm" name="shoulder_yaw_l" joint="shoulder_yaw_l" ctrlrange="-2.8 2.8"/>
    <position class="plbm" name="elbow_l" joint="elbow_l" ctrlrange="0 2.6"/>
    <position class="plbm" name="wrist_l" joint="wrist_l" ctrlrange="-1.2 1.2"/>
    <position class="plbm" name="shoulder_pitch_r" joint="shoulder_pitch_r" ctrlrange="-3.0 1.0"/>
    <position class="plbm" name="shoulder_roll_r" joint="shoulder_roll_r" ctrlrange="-2.8 0.8"/>
    <position class="plbm" name="shoulder_yaw_r" joint="shoulder_yaw_r" ctrlrange="-2.8 2.8"/>
    <position class="plbm" name="elbow_r" joint="elbow_r" ctrlrange="0 2.6"/>
    <position class="plbm" name="wrist_r" joint="wrist_r" ctrlrange="-1.2 1.2"/>
  </actuator>

  <keyframe>
    <key name="home" qpos="0 0  -0.1 0.1 0 0.3 0  -0.1 -0.1 0 0.3 0"
         ctrl="0 0  -0.1 0.1 0 0.3 0  -0.1 -0.1 0 0.3 0"/>
  </keyframe>
</mujoco>
