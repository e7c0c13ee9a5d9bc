<?xml version="1.0"?>
<!--
  dentnav_arm: a 7-DOF arm holding a contra-angle dental handpiece.

  Kinematics: the published Franka Emika Panda parameters (modified DH, Craig's convention:
  d1 = 0.333, d3 = 0.316, a4 = 0.0825, a5 = -0.0825, d5 = 0.384, a7 = 0.088, d_flange = 0.107 m)
  and the Panda joint position / velocity / torque limits.  Geometry is our own set of
  primitives (cylinders and boxes); masses and inertias are plausible approximations computed
  from that geometry (solid cylinders), with centres of mass offset from the link frames on
  purpose (PyBullet's getLinkState()[0] is the COM, [4] the link frame).

  Frames (all links):
    base          robot base (the world frame of the simulation)
    link1..link7  Panda links, joint1..joint7 revolute about their z axis
    flange        mounting flange, z along the last joint axis
    handpiece     clamp + 110 mm handle along flange z, contra-angle head at z = 135 mm
    tool          the handpiece's tracked LED marker mount (marker plane = xy, LEDs shine along +z)
    tip           drill tip: z along the drill axis, pointing out of the bit (into bone);
                  the 22 mm bit leaves the head along flange +x.
  Units: metres, radians, kilograms.
-->
<robot name="dentnav_arm">
  <material name="grey"><color rgba="0.75 0.75 0.78 1"/></material>
  <material name="white"><color rgba="0.95 0.95 0.95 1"/></material>
  <material name="black"><color rgba="0.1 0.1 0.1 1"/></material>
  <material name="steel"><color rgba="0.6 0.6 0.65 1"/></material>

  <link name="base">
    <inertial>
      <origin xyz="0 0 0.08" rpy="0 0 0"/>
      <mass value="4"/>
      <inertia ixx="0.0189583" ixy="0" ixz="0" iyy="0.0189583" iyz="0" izz="0.01125"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.075" length="0.2"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.1" rpy="0 0 0"/>
      <geometry><cylinder radius="0.075" length="0.2"/></geometry>
    </collision>
  </link>

  <joint name="joint1" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0 0 0.333" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.175" effort="87"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>

  <link name="link1">
    <inertial>
      <origin xyz="0 -0.02 -0.08" rpy="0 0 0"/>
      <mass value="3"/>
      <inertia ixx="0.0112687" ixy="0" ixz="0" iyy="0.0112687" iyz="0" izz="0.0063375"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.09" rpy="0 0 0"/>
      <geometry><cylinder radius="0.065" length="0.18"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.09" rpy="0 0 0"/>
      <geometry><cylinder radius="0.065" length="0.18"/></geometry>
    </collision>
  </link>

  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.7628" upper="1.7628" velocity="2.175" effort="87"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>

  <link name="link2">
    <inertial>
      <origin xyz="0 -0.08 0.01" rpy="0 0 0"/>
      <mass value="3"/>
      <inertia ixx="0.0131687" ixy="0" ixz="0" iyy="0.0063375" iyz="0" izz="0.0131687"/>
    </inertial>
    <visual>
      <origin xyz="0 -0.09 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.065" length="0.2"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 -0.09 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.065" length="0.2"/></geometry>
    </collision>
  </link>

  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0 -0.316 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.175" effort="87"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>

  <link name="link3">
    <inertial>
      <origin xyz="0.03 0.02 -0.07" rpy="0 0 0"/>
      <mass value="2.5"/>
      <inertia ixx="0.00758333" ixy="0" ixz="0" iyy="0.00758333" iyz="0" izz="0.0045"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.08" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.16"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.08" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.16"/></geometry>
    </collision>
  </link>

  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0.0825 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.0718" upper="-0.0698" velocity="2.175" effort="87"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>

  <link name="link4">
    <inertial>
      <origin xyz="-0.04 0.08 0.02" rpy="0 0 0"/>
      <mass value="2.5"/>
      <inertia ixx="0.0105833" ixy="0" ixz="0" iyy="0.0045" iyz="0" izz="0.0105833"/>
    </inertial>
    <visual>
      <origin xyz="-0.04 0.1 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="-0.04 0.1 0" rpy="1.5707963267948966 0 0"/>
      <geometry><cylinder radius="0.06" length="0.2"/></geometry>
    </collision>
  </link>

  <joint name="joint5" type="revolute">
    <parent link="link4"/>
    <child link="link5"/>
    <origin xyz="-0.0825 0.384 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.61" effort="12"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>

  <link name="link5">
    <inertial>
      <origin xyz="0 0.04 -0.12" rpy="0 0 0"/>
      <mass value="2.5"/>
      <inertia ixx="0.0138906" ixy="0" ixz="0" iyy="0.0138906" iyz="0" izz="0.00378125"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.12" rpy="0 0 0"/>
      <geometry><cylinder radius="0.055" length="0.24"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.12" rpy="0 0 0"/>
      <geometry><cylinder radius="0.055" length="0.24"/></geometry>
    </collision>
  </link>

  <joint name="joint6" type="revolute">
    <parent link="link5"/>
    <child link="link6"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.0175" upper="3.7525" velocity="2.61" effort="12"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>

  <link name="link6">
    <inertial>
      <origin xyz="0.05 -0.01 0" rpy="0 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.001875" ixy="0" ixz="0" iyy="0.0027375" iyz="0" izz="0.0027375"/>
    </inertial>
    <visual>
      <origin xyz="0.04 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.05" length="0.12"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0.04 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.05" length="0.12"/></geometry>
    </collision>
  </link>

  <joint name="joint7" type="revolute">
    <parent link="link6"/>
    <child link="link7"/>
    <origin xyz="0.088 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" velocity="2.61" effort="12"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>

  <link name="link7">
    <inertial>
      <origin xyz="0 0 0.07" rpy="0 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0.000831667" ixy="0" ixz="0" iyy="0.000831667" iyz="0" izz="0.00081"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.06" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.08"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.06" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.08"/></geometry>
    </collision>
  </link>

  <joint name="flange_joint" type="fixed">
    <parent link="link7"/>
    <child link="flange"/>
    <origin xyz="0 0 0.107" rpy="0 0 0"/>
  </joint>

  <link name="flange">
    <inertial>
      <origin xyz="0 0 -0.003" rpy="0 0 0"/>
      <mass value="0.05"/>
      <inertia ixx="1.5e-05" ixy="0" ixz="0" iyy="1.5e-05" iyz="0" izz="2.8e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.003" rpy="0 0 0"/>
      <geometry><cylinder radius="0.035" length="0.006"/></geometry>
      <material name="black"/>
    </visual>
  </link>

  <!-- Dental contra-angle handpiece, rigidly clamped on the flange.  No collision shapes:
       the bit must enter the bone block; contact forces are not simulated. -->
  <joint name="handpiece_joint" type="fixed">
    <parent link="flange"/>
    <child link="handpiece"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>

  <link name="handpiece">
    <inertial>
      <origin xyz="0 0 0.06" rpy="0 0 0"/>
      <mass value="0.25"/>
      <inertia ixx="0.000366146" ixy="0" ixz="0" iyy="0.000366146" iyz="0" izz="2.8125e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.01" rpy="0 0 0"/>
      <geometry><cylinder radius="0.032" length="0.02"/></geometry>
      <material name="white"/>
    </visual>
    <visual>
      <origin xyz="0 0 0.075" rpy="0 0 0"/>
      <geometry><cylinder radius="0.011" length="0.11"/></geometry>
      <material name="white"/>
    </visual>
    <visual>
      <origin xyz="0.002 0 0.135" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.0065" length="0.016"/></geometry>
      <material name="white"/>
    </visual>
  </link>

  <!-- LED marker mount: 40 mm above the handle's axis (on the flange -x side, which faces up
       when the drill points down), marker plane parallel to the handle, LEDs along -x_flange. -->
  <joint name="tool_joint" type="fixed">
    <parent link="handpiece"/>
    <child link="tool"/>
    <origin xyz="-0.04 0 0.07" rpy="0 -1.5707963267948966 0"/>
  </joint>

  <link name="tool">
    <inertial>
      <origin xyz="0 0 -0.004" rpy="0 0 0"/>
      <mass value="0.03"/>
      <inertia ixx="6.29e-06" ixy="0" ixz="0" iyy="9.04e-06" iyz="0" izz="1.525e-05"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.002" rpy="0 0 0"/>
      <geometry><box size="0.06 0.05 0.004"/></geometry>
      <material name="black"/>
    </visual>
    <visual>
      <origin xyz="0 0 -0.019" rpy="0 0 0"/>
      <geometry><cylinder radius="0.003" length="0.03"/></geometry>
      <material name="black"/>
    </visual>
  </link>

  <!-- Drill bit: leaves the head along flange +x; tip 28 mm from the handle's axis. -->
  <joint name="tip_joint" type="fixed">
    <parent link="handpiece"/>
    <child link="tip"/>
    <origin xyz="0.028 0 0.135" rpy="0 1.5707963267948966 0"/>
  </joint>

  <link name="tip">
    <inertial>
      <origin xyz="0 0 -0.011" rpy="0 0 0"/>
      <mass value="0.002"/>
      <inertia ixx="8.11667e-08" ixy="0" ixz="0" iyy="8.11667e-08" iyz="0" izz="1e-09"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.011" rpy="0 0 0"/>
      <geometry><cylinder radius="0.001" length="0.022"/></geometry>
      <material name="steel"/>
    </visual>
  </link>
</robot>
