<?xml version="1.0" encoding="utf-8"?>
<robot xmlns:drake='http://drake.mit.edu' name="panda_hand">
  <link name="panda_hand">
    <inertial>
      <mass value="0.73"/>
      <origin xyz="0 0.0015244 0.0275912" rpy="0 0 0"/>
      <inertia ixx="0.00278560230025" ixy="0.0" ixz="0.0" iyy="0.000400033405336" iyz="0.0" izz="0.00256378041832"/>
    </inertial>
    <visual>
      <origin rpy="0 0 0"/>
      <geometry>
        <mesh filename="package://drake_models/franka_description/meshes/visual/hand.gltf"/>
      </geometry>
    </visual>
    <collision name="hand_flange">
      <origin rpy="0 0 0" xyz="0 0 0"/>
      <geometry>
        <box size="0.063 0.208 0.02"/>
      </geometry>
      <drake:proximity_properties>
        <drake:compliant_hydroelastic/>
        <drake:hydroelastic_modulus value="5e+07"/>
        <drake:hunt_crossley_dissipation value="5.0"/>
        <drake:mu_dynamic value="0.5"/>
        <drake:mu_static value="0.6"/>
      </drake:proximity_properties>
    </collision>
    <collision name="hand_body">
      <origin rpy="0 0 0" xyz="0 0 0.038"/>
      <geometry>
        <box size="0.044 0.204 0.056"/>
      </geometry>
      <drake:proximity_properties>
        <drake:compliant_hydroelastic/>
        <drake:hydroelastic_modulus value="5e+07"/>
        <drake:hunt_crossley_dissipation value="5.0"/>
        <drake:mu_dynamic value="0.5"/>
        <drake:mu_static value="0.6"/>
      </drake:proximity_properties>
    </collision>
  </link>
  <link name="panda_leftfinger">
    <inertial>
      <mass value="0.1"/>
      <origin xyz="0 0.0145644 0.0227941" rpy="0 0 0"/>
      <inertia ixx="3.01220925051e-05" ixy="0.0" ixz="0.0" iyy="2.95873808038e-05" iyz="0.0" izz="6.95125211657e-06"/>
    </inertial>
    <visual>
      <origin rpy="1.57079632679 0 0" xyz="0 0 0"/>
      <geometry>
        <mesh filename="package://drake_models/franka_description/meshes/visual/finger.gltf"/>
      </geometry>
    </visual>
    <collision name="pad">
      <origin rpy="0 0 0" xyz="0 0.004 0.045"/>
      <geometry>
        <box size="0.018 0.008 0.018"/>
      </geometry>
      <drake:proximity_properties>
        <drake:compliant_hydroelastic/>
        <drake:hydroelastic_modulus value="1e+06"/>
        <drake:hunt_crossley_dissipation value="5.0"/>
        <drake:mu_dynamic value="1"/>
        <drake:mu_static value="1.1"/>
      </drake:proximity_properties>
    </collision>
    <collision name="finger_body">
      <origin rpy="0 0 0" xyz="0 0.017 0.017"/>
      <geometry>
        <box size="0.021 0.018 0.034"/>
      </geometry>
      <drake:proximity_properties>
        <drake:compliant_hydroelastic/>
        <drake:hydroelastic_modulus value="5e+07"/>
        <drake:hunt_crossley_dissipation value="5.0"/>
        <drake:mu_dynamic value="0.5"/>
        <drake:mu_static value="0.6"/>
      </drake:proximity_properties>
    </collision>
  </link>
  <link name="panda_rightfinger">
    <inertial>
      <mass value="0.1"/>
      <origin xyz="0 0.0145644 0.0227941" rpy="0 0 3.14159265359"/>
      <inertia ixx="3.01220925051e-05" ixy="0.0" ixz="0.0" iyy="2.95873808038e-05" iyz="0.0" izz="6.95125211657e-06"/>
    </inertial>
    <visual>
      <origin rpy="1.57079632679 0 3.14159265359" xyz="0 0 0"/>
      <geometry>
        <mesh filename="package://drake_models/franka_description/meshes/visual/finger.gltf"/>
      </geometry>
    </visual>
    <collision name="pad">
      <origin rpy="0 0 0" xyz="0 -0.004 0.045"/>
      <geometry>
        <box size="0.018 0.008 0.018"/>
      </geometry>
      <drake:proximity_properties>
        <drake:compliant_hydroelastic/>
        <drake:hydroelastic_modulus value="1e+06"/>
        <drake:hunt_crossley_dissipation value="5.0"/>
        <drake:mu_dynamic value="1"/>
        <drake:mu_static value="1.1"/>
      </drake:proximity_properties>
    </collision>
    <collision name="finger_body">
      <origin rpy="0 0 0" xyz="0 -0.017 0.017"/>
      <geometry>
        <box size="0.021 0.018 0.034"/>
      </geometry>
      <drake:proximity_properties>
        <drake:compliant_hydroelastic/>
        <drake:hydroelastic_modulus value="5e+07"/>
        <drake:hunt_crossley_dissipation value="5.0"/>
        <drake:mu_dynamic value="0.5"/>
        <drake:mu_static value="0.6"/>
      </drake:proximity_properties>
    </collision>
  </link>
  <joint name="panda_finger_joint1" type="prismatic">
    <parent link="panda_hand"/>
    <child link="panda_rightfinger"/>
    <origin rpy="0 0 0" xyz="0 0 0.0584"/>
    <axis xyz="0 1 0"/>
    <limit effort="20" lower="-0.045" upper="0.0" velocity="0.2" drake:acceleration="1.0"/>
  </joint>
  <joint name="panda_finger_joint2" type="prismatic">
    <parent link="panda_hand"/>
    <child link="panda_leftfinger"/>
    <origin rpy="0 0 0" xyz="0 0 0.0584"/>
    <axis xyz="0 1 0"/>
    <limit effort="20" lower="0.0" upper="0.045" velocity="0.2" drake:acceleration="1.0"/>
  </joint>
  <link name="panda_finger_tip_center"/>
  <joint name="_frame_weld1" type="fixed">
    <origin rpy="0 0 0" xyz="0 0 0.112"/>
    <parent link="panda_hand"/>
    <child link="panda_finger_tip_center"/>
  </joint>
  <transmission name="panda_finger_tran1">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="panda_finger_joint1">
      <hardwareInterface>PositionJointInterface</hardwareInterface>
    </joint>
    <actuator name="panda_finger_motor1">
      <hardwareInterface>PositionJointInterface</hardwareInterface>
      <mechanicalReduction>1</mechanicalReduction>
    </actuator>
  </transmission>
  <transmission name="panda_finger_tran2">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="panda_finger_joint2">
      <hardwareInterface>PositionJointInterface</hardwareInterface>
    </joint>
    <actuator name="panda_finger_motor2">
      <hardwareInterface>PositionJointInterface</hardwareInterface>
      <mechanicalReduction>1</mechanicalReduction>
    </actuator>
  </transmission>
</robot>
