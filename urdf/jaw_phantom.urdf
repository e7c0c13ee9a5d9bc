<?xml version="1.0"?>
<!--
  jaw_phantom: a mandible phantom for the simulated robot-held drilling.

  One rigid body; the simulation moves it kinematically (resetBasePositionAndOrientation) to
  model patient motion (drift, breathing-like oscillation, sudden jerk).  No collision shapes:
  the drill enters the bone block, cutting forces are not simulated.

  Frames:
    jaw      phantom reference; origin at the centre of the bone block's top (crest) surface,
             x along the arch segment, z out of the bone (occlusal direction).  The base link's
             inertial frame coincides with the link frame.
    bone     the bone block: origin at the centre of its top surface, z up (out of the bone);
             40 mm (x) × 12 mm (y) × 25 mm (z) below the origin.
    stent    the stent plate clipped on the teeth, carrying the patient marker arm.
    patient  the patient (stent) LED marker frame: marker plane = xy, LEDs shine along +z
             (tilted 65° about x toward +y, the camera side: the camera sees the marker
             plane at ≈ 37° from its normal — a slanted marker's tilt shows as lateral
             foreshortening, which a stereo camera measures ~6× better than depth, so its
             rotation is tracked ~3–4× better than face-on; see robot/marker_refine.py).
  Units: metres, radians, kilograms.
-->
<robot name="jaw_phantom">
  <material name="bone"><color rgba="0.93 0.89 0.78 1"/></material>
  <material name="gum"><color rgba="0.85 0.55 0.55 1"/></material>
  <material name="black"><color rgba="0.1 0.1 0.1 1"/></material>

  <link name="jaw">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.4"/>
      <inertia ixx="0.0002" ixy="0" ixz="0" iyy="0.0002" iyz="0" izz="0.0003"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.032" rpy="0 0 0"/>
      <geometry><box size="0.07 0.03 0.014"/></geometry>
      <material name="gum"/>
    </visual>
  </link>

  <joint name="bone_joint" type="fixed">
    <parent link="jaw"/>
    <child link="bone"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>

  <link name="bone">
    <inertial>
      <origin xyz="0 0 -0.0125" rpy="0 0 0"/>
      <mass value="0.02"/>
      <inertia ixx="1.28e-06" ixy="0" ixz="0" iyy="3.71e-06" iyz="0" izz="2.91e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.0125" rpy="0 0 0"/>
      <geometry><box size="0.04 0.012 0.025"/></geometry>
      <material name="bone"/>
    </visual>
  </link>

  <joint name="stent_joint" type="fixed">
    <parent link="jaw"/>
    <child link="stent"/>
    <origin xyz="0.025 0.012 0.004" rpy="0 0 0"/>
  </joint>

  <link name="stent">
    <inertial>
      <origin xyz="0 0.018 0.006" rpy="0 0 0"/>
      <mass value="0.01"/>
      <inertia ixx="1e-06" ixy="0" ixz="0" iyy="1e-06" iyz="0" izz="1e-06"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.012 0.01 0.008"/></geometry>
      <material name="black"/>
    </visual>
    <visual>
      <origin xyz="0 0.018 0.006" rpy="-0.5236 0 0"/>
      <geometry><box size="0.004 0.036 0.004"/></geometry>
      <material name="black"/>
    </visual>
  </link>

  <joint name="patient_joint" type="fixed">
    <parent link="stent"/>
    <child link="patient"/>
    <origin xyz="0 0.036 0.014" rpy="-1.1344640137963142 0 0"/>
  </joint>

  <link name="patient">
    <inertial>
      <origin xyz="0 0 -0.002" rpy="0 0 0"/>
      <mass value="0.02"/>
      <inertia ixx="4.2e-06" ixy="0" ixz="0" iyy="6e-06" iyz="0" izz="1e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.002" rpy="0 0 0"/>
      <geometry><box size="0.06 0.05 0.004"/></geometry>
      <material name="black"/>
    </visual>
  </link>
</robot>
