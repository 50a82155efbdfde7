<?xml version="1.0"?>
<!--
  Differential-drive robot for swarm_env (own design, MIT like the package).

  This file is the single source of the robot's parameters: swarm_env.robots.model.RobotModel
  parses the wheel radius (wheel geometry), the axle length (distance between the two wheel
  joint origins) and the wheel speed limit (joint <limit velocity>) from it, and
  swarm_env.robots.RobotWorld reads the motor torque from <limit effort> via PyBullet.

  Frame: x forward, y left, z up. The base link origin is the midpoint of the wheel axle, so
  the base position is the reference point of the unicycle model. Standing on the ground the
  base origin is one wheel radius (0.10 m) above it.

  Numbers:
    chassis  box 0.32 x 0.24 x 0.10 m, 4.0 kg, centred on the axle
    battery  1.5 kg point-like ballast 0.10 m behind the axle (inside the chassis): puts the
             centre of mass 2.2 cm behind the axle so the robot rests on three points
    wheels   r = 0.10 m, 0.04 m wide, 0.5 kg, joint origins at y = +-0.15 m (axle length
             0.30 m), limit 100 rad/s (10 m/s ground speed), motor torque 3.0 N m
             (about 9 m/s^2 of forward acceleration: the swarm model's members
             accelerate at up to ~10 m/s^2 in steady state, and a weaker motor makes the
             robots lag them, which the re-initialisation then feeds back into T; below
             the ~5.4 N m the tyres transmit at rest, so a speed step slips only a little at launch
             (tests/test_robots.py measures it), and below the 8 N m that would lift them off the ground),
             tyre friction 2.0 (x 1.0 of the ground, a grippy rubber on a sports floor):
             the outer members need ~9 m/s^2 of lateral acceleration at ~9 m/s
    casters  spheres r = 0.05 m, 0.1 kg, fixed joints, lateral friction 0.01 (ball casters);
             the rear one touches the ground, the front one is 5 mm clear of it and only
             catches the robot when it pitches forward (hard braking)
    nose     white 0.08 x 0.18 x 0.01 m plate on the front of the chassis top (visual)
    total    6.71 kg; 82 % of the weight on the wheels at rest
  Why spheres for the wheel collision shape: Bullet's cylinder-vs-ground contact jumps between
  the tyre edges and makes a rolling wheel hop (more than half the steps without load at
  240 Hz), which ruins traction and the effective track width; a sphere of the wheel radius
  has a single contact point in the wheel's mid-plane and rolls smoothly. The visual stays a
  cylinder. The sphere reaches 0.10 m sideways from the wheel centre; self-collision is off.
  Why one touching caster: two wheels and two touching casters share the weight in a
  statically indeterminate way, and Bullet then sometimes leaves the wheels almost unloaded.
  Inertias are the solid-body formulas: box m (b^2 + c^2) / 12, cylinder m r^2 / 2 about its
  axis and m (3 r^2 + h^2) / 12 across it, sphere 2 m r^2 / 5.
-->
<robot name="swarm_diffdrive">
  <material name="chassis_grey">
    <color rgba="0.6 0.6 0.6 1"/>
  </material>
  <material name="wheel_black">
    <color rgba="0.15 0.15 0.15 1"/>
  </material>
  <material name="caster_grey">
    <color rgba="0.4 0.4 0.4 1"/>
  </material>
  <material name="nose_white">
    <color rgba="1 1 1 1"/>
  </material>

  <link name="chassis">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="4.0"/>
      <!-- ixx = 4 (0.24^2 + 0.10^2) / 12, iyy = 4 (0.32^2 + 0.10^2) / 12,
           izz = 4 (0.32^2 + 0.24^2) / 12 -->
      <inertia ixx="0.022533" ixy="0" ixz="0" iyy="0.037467" iyz="0" izz="0.053333"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <box size="0.32 0.24 0.10"/>
      </geometry>
      <material name="chassis_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <box size="0.32 0.24 0.10"/>
      </geometry>
    </collision>
  </link>

  <!-- Wheels: the link frame stays parallel to the chassis, the joint turns about +y so a
       positive wheel speed drives the robot forward (+x); the cylinder (axis along its own z)
       is rolled by -90 deg about x to lie along y. The collision shape is a sphere of the
       wheel radius (see the header). Inertia in the link frame:
       ixx = izz = 0.5 (3 0.10^2 + 0.04^2) / 12, iyy = 0.5 0.10^2 / 2. -->
  <link name="left_wheel">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.00131667" ixy="0" ixz="0" iyy="0.0025" iyz="0" izz="0.00131667"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
      <geometry>
        <cylinder radius="0.10" length="0.04"/>
      </geometry>
      <material name="wheel_black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <sphere radius="0.10"/>
      </geometry>
    </collision>
    <contact>
      <lateral_friction value="2.0"/>
      <rolling_friction value="0.0"/>
      <spinning_friction value="0.0"/>
    </contact>
  </link>

  <link name="right_wheel">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.00131667" ixy="0" ixz="0" iyy="0.0025" iyz="0" izz="0.00131667"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/>
      <geometry>
        <cylinder radius="0.10" length="0.04"/>
      </geometry>
      <material name="wheel_black"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <sphere radius="0.10"/>
      </geometry>
    </collision>
    <contact>
      <lateral_friction value="2.0"/>
      <rolling_friction value="0.0"/>
      <spinning_friction value="0.0"/>
    </contact>
  </link>

  <joint name="left_wheel_joint" type="continuous">
    <parent link="chassis"/>
    <child link="left_wheel"/>
    <origin xyz="0 0.15 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="3.0" velocity="100.0"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>

  <joint name="right_wheel_joint" type="continuous">
    <parent link="chassis"/>
    <child link="right_wheel"/>
    <origin xyz="0 -0.15 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit effort="3.0" velocity="100.0"/>
    <dynamics damping="0.0" friction="0.0"/>
  </joint>

  <!-- Casters: spheres of radius 0.05 m, the rear one touching the ground (centre 0.05 m
       below the base origin), the front one 5 mm higher. Fixed joints, so there is no motor
       to disable; the low lateral friction lets them slide like ball casters.
       Inertia 2 0.1 0.05^2 / 5 = 1e-4. -->
  <link name="front_caster">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <sphere radius="0.05"/>
      </geometry>
      <material name="caster_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <sphere radius="0.05"/>
      </geometry>
    </collision>
    <contact>
      <lateral_friction value="0.01"/>
      <rolling_friction value="0.0"/>
      <spinning_friction value="0.0"/>
    </contact>
  </link>

  <link name="rear_caster">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <sphere radius="0.05"/>
      </geometry>
      <material name="caster_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <sphere radius="0.05"/>
      </geometry>
    </collision>
    <contact>
      <lateral_friction value="0.01"/>
      <rolling_friction value="0.0"/>
      <spinning_friction value="0.0"/>
    </contact>
  </link>

  <joint name="front_caster_joint" type="fixed">
    <parent link="chassis"/>
    <child link="front_caster"/>
    <origin xyz="0.12 0 -0.045" rpy="0 0 0"/>
  </joint>

  <joint name="rear_caster_joint" type="fixed">
    <parent link="chassis"/>
    <child link="rear_caster"/>
    <origin xyz="-0.12 0 -0.05" rpy="0 0 0"/>
  </joint>

  <!-- Heading marker: a white plate on the front quarter of the chassis top, so the robot's
       heading is visible from a top-down camera. Visual only (no collision), tiny mass. -->
  <link name="nose">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.01"/>
      <inertia ixx="1e-6" ixy="0" ixz="0" iyy="1e-6" iyz="0" izz="1e-6"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <box size="0.08 0.18 0.01"/>
      </geometry>
      <material name="nose_white"/>
    </visual>
  </link>

  <joint name="nose_joint" type="fixed">
    <parent link="chassis"/>
    <child link="nose"/>
    <origin xyz="0.11 0 0.055" rpy="0 0 0"/>
  </joint>

  <!-- Battery: ballast inside the rear of the chassis (no geometry). Inertia of a
       0.08 x 0.16 x 0.04 m block of 1.5 kg. -->
  <link name="battery">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.0052" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.0058"/>
    </inertial>
  </link>

  <joint name="battery_joint" type="fixed">
    <parent link="chassis"/>
    <child link="battery"/>
    <origin xyz="-0.10 0 -0.02" rpy="0 0 0"/>
  </joint>
</robot>
