<!--
  TurtleBot4-like robot on an iRobot Create 3 base (standard TurtleBot4 figures).
  Frame: x forward, y left, z up; origin on the floor under the middle of the wheel axle.
  Every figure and its source is listed in README.md next to this file.
-->
<mujoco model="turtlebot4">
  <compiler angle="radian" autolimits="true"/>
  <option integrator="implicitfast" timestep="0.002" noslip_iterations="2"/>

  <default>
    <default class="turtlebot4">
      <geom contype="0" conaffinity="0" group="1"/>
      <!-- Hull: touches other hulls and the lab's walls (bit 2), never the floor. -->
      <default class="hull">
        <geom type="cylinder" contype="2" conaffinity="2" group="3" rgba="0.2 0.2 0.2 0.3"/>
      </default>
      <!-- Wheels and caster: touch only the floor (bit 1). A wheel touches the floor as a sphere of the
           wheel's radius (one contact point instead of a cylinder's two: cheaper, same rolling). -->
      <default class="wheel">
        <geom type="sphere" size="0.03575" contype="0" conaffinity="1" group="3"
              friction="1.0 0.005 0.0001" rgba="0.1 0.1 0.1 1"/>
        <joint type="hinge" axis="0 1 0" damping="0.001" armature="0.0005"/>
      </default>
      <default class="caster">
        <!-- condim 1 with priority: the contact takes this geom's condim, normal force only (a frictionless ball). -->
        <geom type="sphere" size="0.015" contype="0" conaffinity="1" condim="1" priority="1" group="3" rgba="0.6 0.6 0.6 1"/>
      </default>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" mass="0"/>
      </default>
      <!-- Wheel speed limit = 0.306 m/s / 0.03575 m = 8.5594 rad/s. -->
      <velocity kv="0.6" ctrlrange="-8.5594 8.5594" forcerange="-0.12 0.12"/>
    </default>
  </default>

  <worldbody>
    <body name="base" childclass="turtlebot4" pos="0 0 0">
      <freejoint name="root"/>
      <!-- 3.945 kg in all: 3.745 kg here + two 0.1 kg wheels; COM 3 cm ahead of the axle. -->
      <inertial pos="0.03 0 0.08" mass="3.745" diaginertia="0.057 0.057 0.051"/>
      <!-- Collision envelope: the Create 3 base shell's 0.342 m diameter, up to the 0.351 m top (the URDF's
           0.33 m collision cylinder is smaller than the real shell; judging safety on it would be too kind). -->
      <geom name="hull" class="hull" size="0.171 0.168" pos="0 0 0.183"/>
      <geom name="caster" class="caster" pos="0.13 0 0.015"/>
      <!-- The shell's rear edge, 5 mm above the floor: it stops a backward pitch, as on the real base. -->
      <geom name="rear_skid" class="caster" pos="-0.13 0 0.02"/>
      <!-- Looks: Create 3 base (0.342 m diameter), TurtleBot4 shelf, posts, top plate, lidar, marker. -->
      <geom name="base_shell" class="visual" type="cylinder" size="0.171 0.0425" pos="0 0 0.0575" rgba="0.85 0.85 0.85 1"/>
      <geom name="shelf" class="visual" type="cylinder" size="0.16 0.004" pos="0 0 0.2" rgba="0.15 0.15 0.15 1"/>
      <geom name="post_fl" class="visual" type="cylinder" size="0.006 0.125" pos="0.09 0.09 0.225" rgba="0.6 0.6 0.6 1"/>
      <geom name="post_fr" class="visual" type="cylinder" size="0.006 0.125" pos="0.09 -0.09 0.225" rgba="0.6 0.6 0.6 1"/>
      <geom name="post_bl" class="visual" type="cylinder" size="0.006 0.125" pos="-0.09 0.09 0.225" rgba="0.6 0.6 0.6 1"/>
      <geom name="post_br" class="visual" type="cylinder" size="0.006 0.125" pos="-0.09 -0.09 0.225" rgba="0.6 0.6 0.6 1"/>
      <geom name="lidar" class="visual" type="cylinder" size="0.035 0.02" pos="0 0 0.12" rgba="0.1 0.1 0.1 1"/>
      <geom name="top_plate" class="visual" type="cylinder" size="0.16 0.004" pos="0 0 0.347" rgba="0.15 0.15 0.15 1"/>
      <geom name="marker" class="visual" type="cylinder" size="0.12 0.002" pos="0 0 0.353" material="marker"/>
      <geom name="nose" class="visual" type="box" size="0.02 0.01 0.002" pos="0.14 0 0.353" rgba="1 1 1 1"/>
      <site name="center" pos="0 0 0.05"/>
      <body name="left_wheel" pos="0 0.1165 0.03575">
        <joint name="left_wheel" class="wheel"/>
        <inertial pos="0 0 0" mass="0.1" diaginertia="0.00004 0.00007 0.00004"/>
        <geom name="left_wheel" class="wheel"/>
        <geom name="left_tyre" class="visual" type="cylinder" size="0.03575 0.009" euler="1.5707963 0 0" rgba="0.1 0.1 0.1 1"/>
      </body>
      <body name="right_wheel" pos="0 -0.1165 0.03575">
        <joint name="right_wheel" class="wheel"/>
        <inertial pos="0 0 0" mass="0.1" diaginertia="0.00004 0.00007 0.00004"/>
        <geom name="right_wheel" class="wheel"/>
        <geom name="right_tyre" class="visual" type="cylinder" size="0.03575 0.009" euler="1.5707963 0 0" rgba="0.1 0.1 0.1 1"/>
      </body>
    </body>
  </worldbody>

  <asset>
    <!-- The lab builder recolours this per robot (red, blue, green, yellow). -->
    <material name="marker" rgba="0.5 0.5 0.5 1"/>
  </asset>

  <actuator>
    <velocity name="left_wheel" class="turtlebot4" joint="left_wheel"/>
    <velocity name="right_wheel" class="turtlebot4" joint="right_wheel"/>
  </actuator>

  <sensor>
    <jointvel name="left_wheel_vel" joint="left_wheel"/>
    <jointvel name="right_wheel_vel" joint="right_wheel"/>
  </sensor>
</mujoco>
