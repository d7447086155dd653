<?xml version="1.0"?>
<!-- Kinova Jaco2 7-DOF spherical-wrist arm with the KG-3 three-finger gripper (j2s7s300).
     Written from the joint table of Kinova's public description (kinova_description j2s7s300):
     origins, axes, position limits, velocity limits and efforts. Kinematics only: no meshes,
     no inertias. Checked by crates/robot/tests/kinematics.rs against Kinova's Home and
     Vertical cross-checks and its DH lengths. -->
<robot name="j2s7s300">
  <link name="j2s7s300_link_base"/>
  <link name="j2s7s300_link_1"/>
  <joint name="j2s7s300_joint_1" type="continuous">
    <parent link="j2s7s300_link_base"/>
    <child link="j2s7s300_link_1"/>
    <origin xyz="0 0 0.15675" rpy="0 3.141592653589793 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="40" velocity="0.6283"/>
  </joint>
  <link name="j2s7s300_link_2"/>
  <joint name="j2s7s300_joint_2" type="revolute">
    <parent link="j2s7s300_link_1"/>
    <child link="j2s7s300_link_2"/>
    <origin xyz="0 0.0016 -0.11875" rpy="-1.5707963267948966 0 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit lower="0.8203" upper="5.46288" effort="80" velocity="0.6283"/>
  </joint>
  <link name="j2s7s300_link_3"/>
  <joint name="j2s7s300_joint_3" type="continuous">
    <parent link="j2s7s300_link_2"/>
    <child link="j2s7s300_link_3"/>
    <origin xyz="0 -0.205 0" rpy="-1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit effort="40" velocity="0.6283"/>
  </joint>
  <link name="j2s7s300_link_4"/>
  <joint name="j2s7s300_joint_4" type="revolute">
    <parent link="j2s7s300_link_3"/>
    <child link="j2s7s300_link_4"/>
    <origin xyz="0 0 -0.205" rpy="1.5707963267948966 0 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit lower="0.5236" upper="5.75959" effort="40" velocity="0.6283"/>
  </joint>
  <link name="j2s7s300_link_5"/>
  <joint name="j2s7s300_joint_5" type="continuous">
    <parent link="j2s7s300_link_4"/>
    <child link="j2s7s300_link_5"/>
    <origin xyz="0 0.2073 -0.0114" rpy="-1.5707963267948966 0 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit effort="20" velocity="0.8378"/>
  </joint>
  <link name="j2s7s300_link_6"/>
  <joint name="j2s7s300_joint_6" type="revolute">
    <parent link="j2s7s300_link_5"/>
    <child link="j2s7s300_link_6"/>
    <origin xyz="0 0 -0.10375" rpy="1.5707963267948966 0 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit lower="1.13446" upper="5.14872" effort="20" velocity="0.8378"/>
  </joint>
  <link name="j2s7s300_link_7"/>
  <joint name="j2s7s300_joint_7" type="continuous">
    <parent link="j2s7s300_link_6"/>
    <child link="j2s7s300_link_7"/>
    <origin xyz="0 0.10375 0" rpy="-1.5707963267948966 0 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit effort="20" velocity="0.8378"/>
  </joint>
  <link name="j2s7s300_end_effector"/>
  <joint name="j2s7s300_joint_end_effector" type="fixed">
    <parent link="j2s7s300_link_7"/>
    <child link="j2s7s300_end_effector"/>
    <origin xyz="0 0 -0.16" rpy="3.141592653589793 0 1.5707963267948966"/>
  </joint>
  <!-- KG-3 fingers: proximal joints 0 (open) … 1.51 rad (closed). Their orientations are not
       needed by the arm's kinematics and are left at identity. -->
  <link name="j2s7s300_link_finger_1"/>
  <joint name="j2s7s300_joint_finger_1" type="revolute">
    <parent link="j2s7s300_link_7"/>
    <child link="j2s7s300_link_finger_1"/>
    <origin xyz="0.00279 0.03126 -0.11467" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="1.51" effort="2" velocity="1"/>
  </joint>
  <link name="j2s7s300_link_finger_2"/>
  <joint name="j2s7s300_joint_finger_2" type="revolute">
    <parent link="j2s7s300_link_7"/>
    <child link="j2s7s300_link_finger_2"/>
    <origin xyz="0.02226 -0.02707 -0.11482" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="1.51" effort="2" velocity="1"/>
  </joint>
  <link name="j2s7s300_link_finger_3"/>
  <joint name="j2s7s300_joint_finger_3" type="revolute">
    <parent link="j2s7s300_link_7"/>
    <child link="j2s7s300_link_finger_3"/>
    <origin xyz="-0.02226 -0.02707 -0.11482" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="1.51" effort="2" velocity="1"/>
  </joint>
</robot>
