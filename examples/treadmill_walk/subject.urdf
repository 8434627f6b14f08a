<?xml version='1.0' encoding='ASCII'?>
<!-- ckf-pin subject model; pelvis_width_m=0.128575 thigh_m(left,right)=(0.411981,0.41412) shank_m(left,right)=(0.424832,0.436006) stature_m=1.71971 knee_hinge_deg.left=(0.64,-15.4,21.49,17.39) knee_hinge_deg.right=(11.19,17.74,-36.04,-26.79) -->
<robot name="treadmill_walk">
  <link name="pelvis">
    <visual name="pelvis_bar">
      <geometry>
        <box size="0.06 0.12857482626589462 0.06"/>
      </geometry>
      <origin xyz="0.0 0.0 0.0" rpy="0.0 -0.0 0.0"/>
      <material name="bone"/>
    </visual>
    <visual name="sacrum">
      <geometry>
        <box size="0.08 0.1 0.12"/>
      </geometry>
      <origin xyz="-0.05 0.0 0.06" rpy="0.0 -0.0 0.0"/>
      <material name="bone"/>
    </visual>
    <visual name="mid_pelvis">
      <geometry>
        <sphere radius="0.025"/>
      </geometry>
      <origin xyz="0.0 0.0 0.0" rpy="0.0 -0.0 0.0"/>
      <material name="joint"/>
    </visual>
  </link>
  <link name="pelvis_imu">
    <visual name="pelvis_imu_box">
      <geometry>
        <box size="0.015 0.05 0.04"/>
      </geometry>
      <origin xyz="0.0 0.0 0.0" rpy="0.0 -0.0 0.0"/>
      <material name="sensor"/>
    </visual>
  </link>
  <link name="left_hip_flexion_link"/>
  <link name="left_hip_adduction_link"/>
  <link name="left_thigh">
    <visual name="left_femur">
      <geometry>
        <cylinder radius="0.035" length="0.4119805810389645"/>
      </geometry>
      <origin xyz="0.0 0.0 -0.20599029051948226" rpy="0.0 -0.0 0.0"/>
      <material name="bone"/>
    </visual>
  </link>
  <link name="left_hip">
    <visual name="left_hip_ball">
      <geometry>
        <sphere radius="0.045"/>
      </geometry>
      <origin xyz="0.0 0.0 0.0" rpy="0.0 -0.0 0.0"/>
      <material name="joint"/>
    </visual>
  </link>
  <link name="left_shank">
    <visual name="left_tibia">
      <geometry>
        <cylinder radius="0.03" length="0.4248323751862495"/>
      </geometry>
      <origin xyz="0.0 0.0 -0.21241618759312475" rpy="0.0 -0.0 0.0"/>
      <material name="bone"/>
    </visual>
    <visual name="left_foot">
      <geometry>
        <box size="0.22 0.08 0.05"/>
      </geometry>
      <origin xyz="0.06 0.0 -0.4648323751862495" rpy="0.0 -0.0 0.0"/>
      <material name="bone"/>
    </visual>
  </link>
  <link name="left_knee">
    <visual name="left_knee_ball">
      <geometry>
        <sphere radius="0.04"/>
      </geometry>
      <origin xyz="0.0 0.0 0.0" rpy="0.0 -0.0 0.0"/>
      <material name="joint"/>
    </visual>
  </link>
  <link name="left_ankle">
    <visual name="left_ankle_ball">
      <geometry>
        <sphere radius="0.035"/>
      </geometry>
      <origin xyz="0.0 0.0 0.0" rpy="0.0 -0.0 0.0"/>
      <material name="joint"/>
    </visual>
  </link>
  <link name="left_shank_imu">
    <visual name="left_shank_imu_box">
      <geometry>
        <box size="0.015 0.04 0.05"/>
      </geometry>
      <origin xyz="0.0 0.0 0.0" rpy="0.0 -0.0 0.0"/>
      <material name="sensor"/>
    </visual>
  </link>
  <link name="right_hip_flexion_link"/>
  <link name="right_hip_adduction_link"/>
  <link name="right_thigh">
    <visual name="right_femur">
      <geometry>
        <cylinder radius="0.035" length="0.41412049819359836"/>
      </geometry>
      <origin xyz="0.0 0.0 -0.20706024909679918" rpy="0.0 -0.0 0.0"/>
      <material name="bone"/>
    </visual>
  </link>
  <link name="right_hip">
    <visual name="right_hip_ball">
      <geometry>
        <sphere radius="0.045"/>
      </geometry>
      <origin xyz="0.0 0.0 0.0" rpy="0.0 -0.0 0.0"/>
      <material name="joint"/>
    </visual>
  </link>
  <link name="right_shank">
    <visual name="right_tibia">
      <geometry>
        <cylinder radius="0.03" length="0.4360058922239492"/>
      </geometry>
      <origin xyz="0.0 0.0 -0.2180029461119746" rpy="0.0 -0.0 0.0"/>
      <material name="bone"/>
    </visual>
    <visual name="right_foot">
      <geometry>
        <box size="0.22 0.08 0.05"/>
      </geometry>
      <origin xyz="0.06 0.0 -0.4760058922239492" rpy="0.0 -0.0 0.0"/>
      <material name="bone"/>
    </visual>
  </link>
  <link name="right_knee">
    <visual name="right_knee_ball">
      <geometry>
        <sphere radius="0.04"/>
      </geometry>
      <origin xyz="0.0 0.0 0.0" rpy="0.0 -0.0 0.0"/>
      <material name="joint"/>
    </visual>
  </link>
  <link name="right_ankle">
    <visual name="right_ankle_ball">
      <geometry>
        <sphere radius="0.035"/>
      </geometry>
      <origin xyz="0.0 0.0 0.0" rpy="0.0 -0.0 0.0"/>
      <material name="joint"/>
    </visual>
  </link>
  <link name="right_shank_imu">
    <visual name="right_shank_imu_box">
      <geometry>
        <box size="0.015 0.04 0.05"/>
      </geometry>
      <origin xyz="0.0 0.0 0.0" rpy="0.0 -0.0 0.0"/>
      <material name="sensor"/>
    </visual>
  </link>
  <joint name="pelvis_imu_fixed" type="fixed">
    <parent link="pelvis"/>
    <child link="pelvis_imu"/>
    <origin xyz="-0.1 0.0 0.05" rpy="0.0 -0.0 0.0"/>
  </joint>
  <joint name="left_hip_flexion" type="revolute">
    <parent link="pelvis"/>
    <child link="left_hip_flexion_link"/>
    <origin xyz="0.0 0.06428741313294731 0.0" rpy="0.0 -0.0 0.0"/>
    <axis xyz="0.0 -1.0 0.0"/>
    <limit effort="300.0" velocity="20.0" lower="-0.7853981633974483" upper="2.6179938779914944"/>
  </joint>
  <joint name="left_hip_adduction" type="revolute">
    <parent link="left_hip_flexion_link"/>
    <child link="left_hip_adduction_link"/>
    <origin xyz="0.0 0.0 0.0" rpy="0.0 -0.0 0.0"/>
    <axis xyz="-1.0 0.0 0.0"/>
    <limit effort="300.0" velocity="20.0" lower="-1.0471975511965976" upper="0.7853981633974483"/>
  </joint>
  <joint name="left_hip_internal_rotation" type="revolute">
    <parent link="left_hip_adduction_link"/>
    <child link="left_thigh"/>
    <origin xyz="0.0 0.0 0.0" rpy="0.0 -0.0 0.0"/>
    <axis xyz="0.0 0.0 -1.0"/>
    <limit effort="300.0" velocity="20.0" lower="-1.2217304763960306" upper="1.2217304763960306"/>
  </joint>
  <joint name="left_hip_fixed" type="fixed">
    <parent link="pelvis"/>
    <child link="left_hip"/>
    <origin xyz="0.0 0.06428741313294731 0.0" rpy="0.0 -0.0 0.0"/>
  </joint>
  <joint name="left_knee_flexion" type="revolute">
    <parent link="left_thigh"/>
    <child link="left_shank"/>
    <origin xyz="0.0 0.0 -0.4119805810389645" rpy="0.012046769764439766 -0.004969929421364015 0.40243236004306043"/>
    <axis xyz="0.36633883264319195 0.8879515422489838 -0.2780969584790073"/>
    <limit effort="300.0" velocity="20.0" lower="0.0" upper="2.792526803190927"/>
  </joint>
  <joint name="left_knee_fixed" type="fixed">
    <parent link="left_shank"/>
    <child link="left_knee"/>
    <origin xyz="0.0 0.0 0.0" rpy="0.0 -0.0 0.0"/>
  </joint>
  <joint name="left_ankle_fixed" type="fixed">
    <parent link="left_shank"/>
    <child link="left_ankle"/>
    <origin xyz="0.0 0.0 -0.4248323751862495" rpy="0.0 -0.0 0.0"/>
  </joint>
  <joint name="left_shank_imu_fixed" type="fixed">
    <parent link="left_shank"/>
    <child link="left_shank_imu"/>
    <origin xyz="0.04 0.0 -0.339865900149" rpy="0.0 -0.0 0.0"/>
  </joint>
  <joint name="right_hip_flexion" type="revolute">
    <parent link="pelvis"/>
    <child link="right_hip_flexion_link"/>
    <origin xyz="0.0 -0.06428741313294731 0.0" rpy="0.0 -0.0 0.0"/>
    <axis xyz="0.0 -1.0 0.0"/>
    <limit effort="300.0" velocity="20.0" lower="-0.7853981633974483" upper="2.6179938779914944"/>
  </joint>
  <joint name="right_hip_adduction" type="revolute">
    <parent link="right_hip_flexion_link"/>
    <child link="right_hip_adduction_link"/>
    <origin xyz="0.0 0.0 0.0" rpy="0.0 -0.0 0.0"/>
    <axis xyz="1.0 0.0 0.0"/>
    <limit effort="300.0" velocity="20.0" lower="-1.0471975511965976" upper="0.7853981633974483"/>
  </joint>
  <joint name="right_hip_internal_rotation" type="revolute">
    <parent link="right_hip_adduction_link"/>
    <child link="right_thigh"/>
    <origin xyz="0.0 0.0 0.0" rpy="0.0 -0.0 0.0"/>
    <axis xyz="0.0 0.0 1.0"/>
    <limit effort="300.0" velocity="20.0" lower="-1.2217304763960306" upper="1.2217304763960306"/>
  </joint>
  <joint name="right_hip_fixed" type="fixed">
    <parent link="pelvis"/>
    <child link="right_hip"/>
    <origin xyz="0.0 -0.06428741313294731 0.0" rpy="0.0 -0.0 0.0"/>
  </joint>
  <joint name="right_knee_flexion" type="revolute">
    <parent link="right_thigh"/>
    <child link="right_shank"/>
    <origin xyz="0.0 0.0 -0.41412049819359836" rpy="-0.049190854558365485 -0.04005779642929607 -0.4875920198907384"/>
    <axis xyz="-0.5883499094171551 0.721814266829079 0.36445651083610026"/>
    <limit effort="300.0" velocity="20.0" lower="0.0" upper="2.792526803190927"/>
  </joint>
  <joint name="right_knee_fixed" type="fixed">
    <parent link="right_shank"/>
    <child link="right_knee"/>
    <origin xyz="0.0 0.0 0.0" rpy="0.0 -0.0 0.0"/>
  </joint>
  <joint name="right_ankle_fixed" type="fixed">
    <parent link="right_shank"/>
    <child link="right_ankle"/>
    <origin xyz="0.0 0.0 -0.4360058922239492" rpy="0.0 -0.0 0.0"/>
  </joint>
  <joint name="right_shank_imu_fixed" type="fixed">
    <parent link="right_shank"/>
    <child link="right_shank_imu"/>
    <origin xyz="0.04 0.0 -0.348804713779" rpy="0.0 -0.0 0.0"/>
  </joint>
  <material name="bone">
    <color rgba="0.9 0.87 0.8 1.0"/>
  </material>
  <material name="joint">
    <color rgba="0.3 0.45 0.8 1.0"/>
  </material>
  <material name="sensor">
    <color rgba="0.95 0.5 0.1 1.0"/>
  </material>
</robot>
