<?xml version="1.0"?>
<robot name="blightscout_xarm6">
  <link name="base_footprint">
    <visual>
      <origin xyz="0 0 0.2" rpy="0 0 0"/>
      <geometry><box size="0.99 0.67 0.36"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.2" rpy="0 0 0"/>
      <geometry><box size="0.99 0.67 0.36"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 -0.095 0.53" rpy="0 0 0"/>
      <geometry><box size="0.2 0.2 0.34"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 -0.095 0.53" rpy="0 0 0"/>
      <geometry><box size="0.2 0.2 0.34"/></geometry>
    </collision>
  </link>
  <link name="link_base">
    <visual>
      <origin xyz="0 0 0.095" rpy="0 0 0"/>
      <geometry><cylinder radius="0.065" length="0.15"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.095" rpy="0 0 0"/>
      <geometry><cylinder radius="0.065" length="0.15"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0.02" rpy="0 0 0"/>
      <geometry><sphere radius="0.065"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.02" rpy="0 0 0"/>
      <geometry><sphere radius="0.065"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0.17" rpy="0 0 0"/>
      <geometry><sphere radius="0.065"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0.17" rpy="0 0 0"/>
      <geometry><sphere radius="0.065"/></geometry>
    </collision>
  </link>
  <joint name="arm_base_mount" type="fixed">
    <parent link="base_footprint"/><child link="link_base"/>
    <origin xyz="0 -0.095 0.70628" rpy="0 0 -1.57079633"/>
  </joint>
  <link name="link1">
    <visual>
      <origin xyz="0 0 -0.055" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.11"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.055" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.11"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 -0.11" rpy="0 0 0"/>
      <geometry><sphere radius="0.06"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.11" rpy="0 0 0"/>
      <geometry><sphere radius="0.06"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.06"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.06"/></geometry>
    </collision>
  </link>
  <joint name="joint1" type="revolute">
    <parent link="link_base"/><child link="link1"/>
    <origin xyz="0 0 0.267" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.28318531" upper="6.28318531" effort="50" velocity="3.14"/>
  </joint>
  <link name="link2">
    <visual>
      <origin xyz="0 -0.14225 0" rpy="0 1.57079633 -1.57079633"/>
      <geometry><cylinder radius="0.055" length="0.2845"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 -0.14225 0" rpy="0 1.57079633 -1.57079633"/>
      <geometry><cylinder radius="0.055" length="0.2845"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.055"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.055"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 -0.2845 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.055"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 -0.2845 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.055"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.02675 -0.2845 0" rpy="0 1.57079633 0"/>
      <geometry><cylinder radius="0.055" length="0.0535"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.02675 -0.2845 0" rpy="0 1.57079633 0"/>
      <geometry><cylinder radius="0.055" length="0.0535"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 -0.2845 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.055"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 -0.2845 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.055"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.0535 -0.2845 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.055"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.0535 -0.2845 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.055"/></geometry>
    </collision>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="0 0 0" rpy="-1.57079633 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.042035" upper="2.024581" effort="50" velocity="3.14"/>
  </joint>
  <link name="link3">
    <visual>
      <origin xyz="0.03875 0 0" rpy="0 1.57079633 0"/>
      <geometry><cylinder radius="0.055" length="0.0775"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.03875 0 0" rpy="0 1.57079633 0"/>
      <geometry><cylinder radius="0.055" length="0.0775"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.055"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.055"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.0775 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.055"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.0775 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.055"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.0775 0.17125 0" rpy="0 1.57079633 1.57079633"/>
      <geometry><cylinder radius="0.05" length="0.3425"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.0775 0.17125 0" rpy="0 1.57079633 1.57079633"/>
      <geometry><cylinder radius="0.05" length="0.3425"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.0775 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.05"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.0775 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.05"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.0775 0.3425 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.05"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.0775 0.3425 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.05"/></geometry>
    </collision>
  </link>
  <joint name="joint3" type="revolute">
    <parent link="link2"/><child link="link3"/>
    <origin xyz="0.0535 -0.2845 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.822271" upper="0.174532" effort="32" velocity="3.14"/>
  </joint>
  <link name="link4">
    <visual>
      <origin xyz="0 0 -0.03" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.06"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.03" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.06"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 -0.06" rpy="0 0 0"/>
      <geometry><sphere radius="0.05"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.06" rpy="0 0 0"/>
      <geometry><sphere radius="0.05"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.05"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.05"/></geometry>
    </collision>
  </link>
  <joint name="joint4" type="revolute">
    <parent link="link3"/><child link="link4"/>
    <origin xyz="0.0775 0.3425 0" rpy="-1.57079633 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.28318531" upper="6.28318531" effort="32" velocity="3.14"/>
  </joint>
  <link name="link5">
    <visual>
      <origin xyz="0.038 0 0" rpy="0 1.57079633 0"/>
      <geometry><cylinder radius="0.045" length="0.076"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.038 0 0" rpy="0 1.57079633 0"/>
      <geometry><cylinder radius="0.045" length="0.076"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.045"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.045"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.076 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.045"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.076 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.045"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.076 0.0485 0" rpy="0 1.57079633 1.57079633"/>
      <geometry><cylinder radius="0.045" length="0.097"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.076 0.0485 0" rpy="0 1.57079633 1.57079633"/>
      <geometry><cylinder radius="0.045" length="0.097"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.076 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.045"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.076 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.045"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.076 0.097 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.045"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.076 0.097 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.045"/></geometry>
    </collision>
  </link>
  <joint name="joint5" type="revolute">
    <parent link="link4"/><child link="link5"/>
    <origin xyz="0 0 0" rpy="1.57079633 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.692969" upper="3.14159265" effort="32" velocity="3.14"/>
  </joint>
  <link name="link6">
    <visual>
      <origin xyz="0 0 -0.015" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.03"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.015" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.03"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 -0.03" rpy="0 0 0"/>
      <geometry><sphere radius="0.04"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 -0.03" rpy="0 0 0"/>
      <geometry><sphere radius="0.04"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.04"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.04"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 -0.0425 0.04" rpy="0 0.39479112 -1.57079633"/>
      <geometry><cylinder radius="0.03" length="0.065"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 -0.0425 0.04" rpy="0 0.39479112 -1.57079633"/>
      <geometry><cylinder radius="0.03" length="0.065"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 -0.03 0.01" rpy="0 0 0"/>
      <geometry><sphere radius="0.03"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 -0.03 0.01" rpy="0 0 0"/>
      <geometry><sphere radius="0.03"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 -0.055 0.07" rpy="0 0 0"/>
      <geometry><sphere radius="0.03"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 -0.055 0.07" rpy="0 0 0"/>
      <geometry><sphere radius="0.03"/></geometry>
    </collision>
    <visual>
      <origin xyz="0 -0.055 0.095" rpy="0 1.57079633 0"/>
      <geometry><cylinder radius="0.035" length="0.1"/></geometry>
    </visual>
    <collision>
      <origin xyz="0 -0.055 0.095" rpy="0 1.57079633 0"/>
      <geometry><cylinder radius="0.035" length="0.1"/></geometry>
    </collision>
    <visual>
      <origin xyz="-0.05 -0.055 0.095" rpy="0 0 0"/>
      <geometry><sphere radius="0.035"/></geometry>
    </visual>
    <collision>
      <origin xyz="-0.05 -0.055 0.095" rpy="0 0 0"/>
      <geometry><sphere radius="0.035"/></geometry>
    </collision>
    <visual>
      <origin xyz="0.05 -0.055 0.095" rpy="0 0 0"/>
      <geometry><sphere radius="0.035"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.05 -0.055 0.095" rpy="0 0 0"/>
      <geometry><sphere radius="0.035"/></geometry>
    </collision>
  </link>
  <joint name="joint6" type="revolute">
    <parent link="link5"/><child link="link6"/>
    <origin xyz="0.076 0.097 0" rpy="-1.57079633 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.28318531" upper="6.28318531" effort="20" velocity="3.14"/>
  </joint>
  <link name="camera_left_optical_frame"/>
  <joint name="camera_left_optical_frame_joint" type="fixed">
    <parent link="link6"/><child link="camera_left_optical_frame"/>
    <origin xyz="-0.02999871 -0.05530762 0.11621929" rpy="0 0 0"/>
  </joint>
  <link name="camera_right_optical_frame"/>
  <joint name="camera_right_optical_frame_joint" type="fixed">
    <parent link="link6"/><child link="camera_right_optical_frame"/>
    <origin xyz="0.03000129 -0.05530762 0.11621929" rpy="0 0 0"/>
  </joint>
</robot>
