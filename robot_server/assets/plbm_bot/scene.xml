<!-- The PLBM bot seated behind a table, with an audience stand-in across it. -->
<mujoco model="plbm_bot scene">
  <include file="plbm_bot.xml"/>
  <statistic center="0.4 0 1.0" extent="1.6"/>
  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <global azimuth="200" elevation="-15" offwidth="640" offheight="480"/>
  </visual>
  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.55 0.65 0.8" rgb2="0.1 0.1 0.15" width="256" height="256"/>
    <texture type="2d" name="floor" builtin="checker" rgb1="0.45 0.45 0.48" rgb2="0.35 0.35 0.38" width="256"
             height="256"/>
    <material name="floor" texture="floor" texrepeat="6 6" reflectance="0.1"/>
    <material name="wood" rgba="0.55 0.38 0.22 1"/>
  </asset>
  <worldbody>
    <light pos="1 -1 3" dir="-0.3 0.3 -1" directional="true" diffuse="0.7 0.7 0.7"/>
    <geom name="floor" type="plane" size="4 4 0.05" material="floor"/>
    <camera name="front" pos="1.5 -0.9 1.6" mode="targetbody" target="neck" fovy="50"/>
    <camera name="side" pos="0.1 -1.7 1.4" mode="targetbody" target="neck" fovy="50"/>
    <!-- the table's front edge is 0.45 m in front of the shoulders, its top 0.30 m below them (elbow height) -->
    <body name="table" pos="0.83 0 0">
      <geom name="table" type="box" size="0.38 0.6 0.02" pos="0 0 0.93" material="wood"/>
      <geom name="table_leg" type="box" size="0.05 0.5 0.455" pos="0.2 0 0.455" material="wood"/>
    </body>
    <body name="audience" pos="1.6 0 0">
      <geom name="audience_body" type="capsule" size="0.18" fromto="0 0 0.5 0 0 1.3" rgba="0.7 0.4 0.4 1"/>
      <geom name="audience_head" type="sphere" size="0.12" pos="0 0 1.55" rgba="0.9 0.75 0.6 1"/>
    </body>
  </worldbody>
</mujoco>
