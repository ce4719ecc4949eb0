<?xml version="1.0"?>
<!--
  UR5-like arm with a simple parallel gripper, for mpn-sim.

  Written by hand from the published UR5 Denavit-Hartenberg table (standard DH,
  metres / radians):
      joint   d         a          alpha
      1       0.089159  0          +pi/2
      2       0         -0.425     0
      3       0         -0.39225   0
      4       0.10915   0          +pi/2
      5       0.09465   0          -pi/2
      6       0.0823    0          0
  Every DH row  Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)  is split so that the joint
  rotation Rz(theta_i) is joint i (axis z of its frame) and the constant part
  Tz(d_i) Tx(a_i) Rx(alpha_i) becomes the <origin> of joint i+1 (xyz = (a_i, 0, d_i),
  rpy = (alpha_i, 0, 0)). The base frame is the DH base frame turned by pi about z
  (as in ROS' ur_description), so that at q = 0 the arm stretches along +x.
  All link offsets of the real arm (shoulder 0.13585, elbow -0.1197, wrist 0.093) are
  folded into d4 = 0.10915, as in the DH model; link collision shapes are simple
  cylinders and boxes on the DH frames.

  Gripper: a palm box on the flange and two prismatic fingers (0 = closed on the
  4 cm cube, 0.02 m = open, each finger). The tool centre point `tcp` is 0.065 m
  beyond the flange along the flange z axis: the centre of the held cube.
  mpn-sim reads the 6 revolute joints on the path base_link -> tcp, and drives all
  prismatic joints from the gripper channel (1.0 = closed = lower limit).

  Validate after editing: `cargo test -p mpn-sim fk` (FK at the zero pose and at
  several hand-derived poses against the DH table).
-->
<robot name="ur5_gripper">
  <link name="base_link">
    <collision>
      <origin xyz="0 0 0.043" rpy="0 0 0"/>
      <geometry><cylinder radius="0.075" length="0.086"/></geometry>
    </collision>
  </link>
  <link name="shoulder_link">
    <collision>
      <origin xyz="0 0 0.089159" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.12"/></geometry>
    </collision>
  </link>
  <link name="upper_arm_link">
    <collision>
      <origin xyz="-0.2125 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.054" length="0.425"/></geometry>
    </collision>
  </link>
  <link name="forearm_link">
    <collision>
      <origin xyz="-0.196125 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry><cylinder radius="0.04" length="0.39225"/></geometry>
    </collision>
  </link>
  <link name="wrist_1_link">
    <collision>
      <origin xyz="0 0 0.054575" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0375" length="0.10915"/></geometry>
    </collision>
  </link>
  <link name="wrist_2_link">
    <collision>
      <origin xyz="0 0 0.047325" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0375" length="0.09465"/></geometry>
    </collision>
  </link>
  <link name="wrist_3_link">
    <collision>
      <origin xyz="0 0 0.04115" rpy="0 0 0"/>
      <geometry><cylinder radius="0.0375" length="0.0823"/></geometry>
    </collision>
  </link>
  <link name="flange"/>
  <link name="gripper_base">
    <collision>
      <origin xyz="0 0 0.0175" rpy="0 0 0"/>
      <geometry><box size="0.1 0.04 0.035"/></geometry>
    </collision>
  </link>
  <link name="left_finger">
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.01 0.02 0.055"/></geometry>
    </collision>
  </link>
  <link name="right_finger">
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.01 0.02 0.055"/></geometry>
    </collision>
  </link>
  <link name="tcp"/>

  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0" rpy="0 0 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.15"/>
  </joint>
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0 0.089159" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150" velocity="3.15"/>
  </joint>
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="-0.425 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="150" velocity="3.15"/>
  </joint>
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="-0.39225 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28" velocity="3.2"/>
  </joint>
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 0 0.10915" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28" velocity="3.2"/>
  </joint>
  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0 0.09465" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28" velocity="3.2"/>
  </joint>
  <joint name="flange_joint" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="flange"/>
    <origin xyz="0 0 0.0823" rpy="0 0 0"/>
  </joint>
  <joint name="gripper_joint" type="fixed">
    <parent link="flange"/>
    <child link="gripper_base"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <joint name="left_finger_joint" type="prismatic">
    <parent link="gripper_base"/>
    <child link="left_finger"/>
    <origin xyz="0.025 0 0.0625" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="0.02" effort="40" velocity="0.1"/>
  </joint>
  <joint name="right_finger_joint" type="prismatic">
    <parent link="gripper_base"/>
    <child link="right_finger"/>
    <origin xyz="-0.025 0 0.0625" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="0" upper="0.02" effort="40" velocity="0.1"/>
    <mimic joint="left_finger_joint" multiplier="1" offset="0"/>
  </joint>
  <joint name="tcp_joint" type="fixed">
    <parent link="gripper_base"/>
    <child link="tcp"/>
    <origin xyz="0 0 0.065" rpy="0 0 0"/>
  </joint>
</robot>
