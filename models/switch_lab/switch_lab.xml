<mujoco model="switch_lab">
  <compiler angle="radian"/>

  <option timestep="0.01" integrator="implicitfast" noslip_iterations="2"/>

  <statistic extent="6.09262" center="2.4 -0.8 0.2"/>

  <visual>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.6 0.6 0.6"/>
  </visual>

  <default>
    <default class="red/main">
      <default class="red/turtlebot4">
        <geom contype="0" conaffinity="0" group="1"/>
        <general ctrlrange="-8.5594 8.5594" forcerange="-0.12 0.12" input="vel" biastype="affine" gainprm="0.6" biasprm="0 0 -0.6"/>
        <default class="red/hull">
          <geom type="cylinder" contype="2" conaffinity="2" group="3" rgba="0.2 0.2 0.2 0.3"/>
        </default>
        <default class="red/wheel">
          <joint armature="0.0005" damping="0.001" axis="0 1 0"/>
          <geom size="0.03575 0 0" conaffinity="1" group="3" rgba="0.1 0.1 0.1 1"/>
        </default>
        <default class="red/caster">
          <geom size="0.015 0 0" conaffinity="1" condim="1" group="3" priority="1" rgba="0.6 0.6 0.6 1"/>
        </default>
        <default class="red/visual">
          <geom group="2" mass="0"/>
        </default>
      </default>
    </default>
    <default class="blue/main">
      <default class="blue/turtlebot4">
        <geom contype="0" conaffinity="0" group="1"/>
        <general ctrlrange="-8.5594 8.5594" forcerange="-0.12 0.12" input="vel" biastype="affine" gainprm="0.6" biasprm="0 0 -0.6"/>
        <default class="blue/hull">
          <geom type="cylinder" contype="2" conaffinity="2" group="3" rgba="0.2 0.2 0.2 0.3"/>
        </default>
        <default class="blue/wheel">
          <joint armature="0.0005" damping="0.001" axis="0 1 0"/>
          <geom size="0.03575 0 0" conaffinity="1" group="3" rgba="0.1 0.1 0.1 1"/>
        </default>
        <default class="blue/caster">
          <geom size="0.015 0 0" conaffinity="1" condim="1" group="3" priority="1" rgba="0.6 0.6 0.6 1"/>
        </default>
        <default class="blue/visual">
          <geom group="2" mass="0"/>
        </default>
      </default>
    </default>
    <default class="green/main">
      <default class="green/turtlebot4">
        <geom contype="0" conaffinity="0" group="1"/>
        <general ctrlrange="-8.5594 8.5594" forcerange="-0.12 0.12" input="vel" biastype="affine" gainprm="0.6" biasprm="0 0 -0.6"/>
        <default class="green/hull">
          <geom type="cylinder" contype="2" conaffinity="2" group="3" rgba="0.2 0.2 0.2 0.3"/>
        </default>
        <default class="green/wheel">
          <joint armature="0.0005" damping="0.001" axis="0 1 0"/>
          <geom size="0.03575 0 0" conaffinity="1" group="3" rgba="0.1 0.1 0.1 1"/>
        </default>
        <default class="green/caster">
          <geom size="0.015 0 0" conaffinity="1" condim="1" group="3" priority="1" rgba="0.6 0.6 0.6 1"/>
        </default>
        <default class="green/visual">
          <geom group="2" mass="0"/>
        </default>
      </default>
    </default>
    <default class="yellow/main">
      <default class="yellow/turtlebot4">
        <geom contype="0" conaffinity="0" group="1"/>
        <general ctrlrange="-8.5594 8.5594" forcerange="-0.12 0.12" input="vel" biastype="affine" gainprm="0.6" biasprm="0 0 -0.6"/>
        <default class="yellow/hull">
          <geom type="cylinder" contype="2" conaffinity="2" group="3" rgba="0.2 0.2 0.2 0.3"/>
        </default>
        <default class="yellow/wheel">
          <joint armature="0.0005" damping="0.001" axis="0 1 0"/>
          <geom size="0.03575 0 0" conaffinity="1" group="3" rgba="0.1 0.1 0.1 1"/>
        </default>
        <default class="yellow/caster">
          <geom size="0.015 0 0" conaffinity="1" condim="1" group="3" priority="1" rgba="0.6 0.6 0.6 1"/>
        </default>
        <default class="yellow/visual">
          <geom group="2" mass="0"/>
        </default>
      </default>
    </default>
  </default>

  <asset>
    <material name="red/marker" rgba="0.86 0.16 0.16 1"/>
    <material name="blue/marker" rgba="0.16 0.35 0.86 1"/>
    <material name="green/marker" rgba="0.16 0.7 0.25 1"/>
    <material name="yellow/marker" rgba="0.95 0.8 0.1 1"/>
  </asset>

  <worldbody>
    <geom name="floor" size="0 0 0.05" pos="2.4 -0.8 0" type="plane" rgba="0.25 0.25 0.28 1"/>
    <geom name="tile_0_0" size="0.385 0.385 0.0005" pos="0 0 0.0005" type="box" contype="0" conaffinity="0" group="2" rgba="0.78 0.78 0.74 1"/>
    <geom name="tile_0_1" size="0.385 0.385 0.0005" pos="0.8 0 0.0005" type="box" contype="0" conaffinity="0" group="2" rgba="0.78 0.78 0.74 1"/>
    <geom name="wall_0_2" size="0.4 0.4 0.15" pos="1.6 0 0.15" type="box" contype="2" conaffinity="2" rgba="0.45 0.33 0.22 1"/>
    <geom name="wall_0_3" size="0.4 0.4 0.15" pos="2.4 0 0.15" type="box" contype="2" conaffinity="2" rgba="0.45 0.33 0.22 1"/>
    <geom name="wall_0_4" size="0.4 0.4 0.15" pos="3.2 0 0.15" type="box" contype="2" conaffinity="2" rgba="0.45 0.33 0.22 1"/>
    <geom name="tile_0_5" size="0.385 0.385 0.0005" pos="4 0 0.0005" type="box" contype="0" conaffinity="0" group="2" rgba="0.78 0.78 0.74 1"/>
    <geom name="tile_0_6" size="0.385 0.385 0.0005" pos="4.8 0 0.0005" type="box" contype="0" conaffinity="0" group="2" rgba="0.78 0.78 0.74 1"/>
    <geom name="tile_1_0" size="0.385 0.385 0.0005" pos="0 -0.8 0.0005" type="box" contype="0" conaffinity="0" group="2" rgba="0.78 0.78 0.74 1"/>
    <geom name="tile_1_1" size="0.385 0.385 0.0005" pos="0.8 -0.8 0.0005" type="box" contype="0" conaffinity="0" group="2" rgba="0.78 0.78 0.74 1"/>
    <geom name="tile_1_2" size="0.385 0.385 0.0005" pos="1.6 -0.8 0.0005" type="box" contype="0" conaffinity="0" group="2" rgba="0.78 0.78 0.74 1"/>
    <geom name="tile_1_3" size="0.385 0.385 0.0005" pos="2.4 -0.8 0.0005" type="box" contype="0" conaffinity="0" group="2" rgba="0.78 0.78 0.74 1"/>
    <geom name="tile_1_4" size="0.385 0.385 0.0005" pos="3.2 -0.8 0.0005" type="box" contype="0" conaffinity="0" group="2" rgba="0.78 0.78 0.74 1"/>
    <geom name="tile_1_5" size="0.385 0.385 0.0005" pos="4 -0.8 0.0005" type="box" contype="0" conaffinity="0" group="2" rgba="0.78 0.78 0.74 1"/>
    <geom name="tile_1_6" size="0.385 0.385 0.0005" pos="4.8 -0.8 0.0005" type="box" contype="0" conaffinity="0" group="2" rgba="0.78 0.78 0.74 1"/>
    <geom name="tile_2_0" size="0.385 0.385 0.0005" pos="0 -1.6 0.0005" type="box" contype="0" conaffinity="0" group="2" rgba="0.78 0.78 0.74 1"/>
    <geom name="tile_2_1" size="0.385 0.385 0.0005" pos="0.8 -1.6 0.0005" type="box" contype="0" conaffinity="0" group="2" rgba="0.78 0.78 0.74 1"/>
    <geom name="wall_2_2" size="0.4 0.4 0.15" pos="1.6 -1.6 0.15" type="box" contype="2" conaffinity="2" rgba="0.45 0.33 0.22 1"/>
    <geom name="wall_2_3" size="0.4 0.4 0.15" pos="2.4 -1.6 0.15" type="box" contype="2" conaffinity="2" rgba="0.45 0.33 0.22 1"/>
    <geom name="wall_2_4" size="0.4 0.4 0.15" pos="3.2 -1.6 0.15" type="box" contype="2" conaffinity="2" rgba="0.45 0.33 0.22 1"/>
    <geom name="tile_2_5" size="0.385 0.385 0.0005" pos="4 -1.6 0.0005" type="box" contype="0" conaffinity="0" group="2" rgba="0.78 0.78 0.74 1"/>
    <geom name="tile_2_6" size="0.385 0.385 0.0005" pos="4.8 -1.6 0.0005" type="box" contype="0" conaffinity="0" group="2" rgba="0.78 0.78 0.74 1"/>
    <geom name="wall_fence_north" size="2.85 0.025 0.15" pos="2.4 0.425 0.15" type="box" contype="2" conaffinity="2" rgba="0.45 0.33 0.22 1"/>
    <geom name="wall_fence_south" size="2.85 0.025 0.15" pos="2.4 -2.025 0.15" type="box" contype="2" conaffinity="2" rgba="0.45 0.33 0.22 1"/>
    <geom name="wall_fence_east" size="0.025 1.2 0.15" pos="5.225 -0.8 0.15" type="box" contype="2" conaffinity="2" rgba="0.45 0.33 0.22 1"/>
    <geom name="wall_fence_west" size="0.025 1.2 0.15" pos="-0.425 -0.8 0.15" type="box" contype="2" conaffinity="2" rgba="0.45 0.33 0.22 1"/>
    <geom name="goal_red" size="0.256 0.256 0.0005" pos="4.8 0 0.0015" type="box" contype="0" conaffinity="0" group="2" rgba="0.86 0.16 0.16 0.8"/>
    <geom name="goal_blue" size="0.256 0.256 0.0005" pos="0 0 0.0015" type="box" contype="0" conaffinity="0" group="2" rgba="0.16 0.35 0.86 0.8"/>
    <geom name="goal_green" size="0.256 0.256 0.0005" pos="4.8 -1.6 0.0015" type="box" contype="0" conaffinity="0" group="2" rgba="0.16 0.7 0.25 0.8"/>
    <geom name="goal_yellow" size="0.256 0.256 0.0005" pos="0 -1.6 0.0015" type="box" contype="0" conaffinity="0" group="2" rgba="0.95 0.8 0.1 0.8"/>
    <light name="sun" pos="2.4 -0.8 4" type="directional"/>
    <frame name="red_start" pos="0.8 0 0">
      <body name="red/base" childclass="red/turtlebot4">
        <inertial pos="0.03 0 0.08" mass="3.745" diaginertia="0.057 0.057 0.051"/>
        <joint name="red/root" type="free"/>
        <geom name="red/hull" class="red/hull" size="0.171 0.168" pos="0 0 0.183"/>
        <geom name="red/caster" class="red/caster" pos="0.13 0 0.015"/>
        <geom name="red/rear_skid" class="red/caster" pos="-0.13 0 0.02"/>
        <geom name="red/base_shell" class="red/visual" size="0.171 0.0425" pos="0 0 0.0575" type="cylinder" rgba="0.85 0.85 0.85 1"/>
        <geom name="red/shelf" class="red/visual" size="0.16 0.004" pos="0 0 0.2" type="cylinder" rgba="0.15 0.15 0.15 1"/>
        <geom name="red/post_fl" class="red/visual" size="0.006 0.125" pos="0.09 0.09 0.225" type="cylinder" rgba="0.6 0.6 0.6 1"/>
        <geom name="red/post_fr" class="red/visual" size="0.006 0.125" pos="0.09 -0.09 0.225" type="cylinder" rgba="0.6 0.6 0.6 1"/>
        <geom name="red/post_bl" class="red/visual" size="0.006 0.125" pos="-0.09 0.09 0.225" type="cylinder" rgba="0.6 0.6 0.6 1"/>
        <geom name="red/post_br" class="red/visual" size="0.006 0.125" pos="-0.09 -0.09 0.225" type="cylinder" rgba="0.6 0.6 0.6 1"/>
        <geom name="red/lidar" class="red/visual" size="0.035 0.02" pos="0 0 0.12" type="cylinder" rgba="0.1 0.1 0.1 1"/>
        <geom name="red/top_plate" class="red/visual" size="0.16 0.004" pos="0 0 0.347" type="cylinder" rgba="0.15 0.15 0.15 1"/>
        <geom name="red/marker" class="red/visual" size="0.12 0.002" pos="0 0 0.353" type="cylinder" material="red/marker"/>
        <geom name="red/nose" class="red/visual" size="0.02 0.01 0.002" pos="0.14 0 0.353" type="box" rgba="1 1 1 1"/>
        <site name="red/center" pos="0 0 0.05"/>
        <body name="red/left_wheel" pos="0 0.1165 0.03575">
          <inertial pos="0 0 0" mass="0.1" diaginertia="4e-05 7e-05 4e-05"/>
          <joint name="red/left_wheel" class="red/wheel"/>
          <geom name="red/left_wheel" class="red/wheel"/>
          <geom name="red/left_tyre" class="red/visual" size="0.03575 0.009" quat="0.707107 0.707107 0 0" type="cylinder" rgba="0.1 0.1 0.1 1"/>
        </body>
        <body name="red/right_wheel" pos="0 -0.1165 0.03575">
          <inertial pos="0 0 0" mass="0.1" diaginertia="4e-05 7e-05 4e-05"/>
          <joint name="red/right_wheel" class="red/wheel"/>
          <geom name="red/right_wheel" class="red/wheel"/>
          <geom name="red/right_tyre" class="red/visual" size="0.03575 0.009" quat="0.707107 0.707107 0 0" type="cylinder" rgba="0.1 0.1 0.1 1"/>
        </body>
      </body>
    </frame>
    <frame name="blue_start" pos="4 0 0" quat="0 0 0 1">
      <body name="blue/base" childclass="blue/turtlebot4">
        <inertial pos="0.03 0 0.08" mass="3.745" diaginertia="0.057 0.057 0.051"/>
        <joint name="blue/root" type="free"/>
        <geom name="blue/hull" class="blue/hull" size="0.171 0.168" pos="0 0 0.183"/>
        <geom name="blue/caster" class="blue/caster" pos="0.13 0 0.015"/>
        <geom name="blue/rear_skid" class="blue/caster" pos="-0.13 0 0.02"/>
        <geom name="blue/base_shell" class="blue/visual" size="0.171 0.0425" pos="0 0 0.0575" type="cylinder" rgba="0.85 0.85 0.85 1"/>
        <geom name="blue/shelf" class="blue/visual" size="0.16 0.004" pos="0 0 0.2" type="cylinder" rgba="0.15 0.15 0.15 1"/>
        <geom name="blue/post_fl" class="blue/visual" size="0.006 0.125" pos="0.09 0.09 0.225" type="cylinder" rgba="0.6 0.6 0.6 1"/>
        <geom name="blue/post_fr" class="blue/visual" size="0.006 0.125" pos="0.09 -0.09 0.225" type="cylinder" rgba="0.6 0.6 0.6 1"/>
        <geom name="blue/post_bl" class="blue/visual" size="0.006 0.125" pos="-0.09 0.09 0.225" type="cylinder" rgba="0.6 0.6 0.6 1"/>
        <geom name="blue/post_br" class="blue/visual" size="0.006 0.125" pos="-0.09 -0.09 0.225" type="cylinder" rgba="0.6 0.6 0.6 1"/>
        <geom name="blue/lidar" class="blue/visual" size="0.035 0.02" pos="0 0 0.12" type="cylinder" rgba="0.1 0.1 0.1 1"/>
        <geom name="blue/top_plate" class="blue/visual" size="0.16 0.004" pos="0 0 0.347" type="cylinder" rgba="0.15 0.15 0.15 1"/>
        <geom name="blue/marker" class="blue/visual" size="0.12 0.002" pos="0 0 0.353" type="cylinder" material="blue/marker"/>
        <geom name="blue/nose" class="blue/visual" size="0.02 0.01 0.002" pos="0.14 0 0.353" type="box" rgba="1 1 1 1"/>
        <site name="blue/center" pos="0 0 0.05"/>
        <body name="blue/left_wheel" pos="0 0.1165 0.03575">
          <inertial pos="0 0 0" mass="0.1" diaginertia="4e-05 7e-05 4e-05"/>
          <joint name="blue/left_wheel" class="blue/wheel"/>
          <geom name="blue/left_wheel" class="blue/wheel"/>
          <geom name="blue/left_tyre" class="blue/visual" size="0.03575 0.009" quat="0.707107 0.707107 0 0" type="cylinder" rgba="0.1 0.1 0.1 1"/>
        </body>
        <body name="blue/right_wheel" pos="0 -0.1165 0.03575">
          <inertial pos="0 0 0" mass="0.1" diaginertia="4e-05 7e-05 4e-05"/>
          <joint name="blue/right_wheel" class="blue/wheel"/>
          <geom name="blue/right_wheel" class="blue/wheel"/>
          <geom name="blue/right_tyre" class="blue/visual" size="0.03575 0.009" quat="0.707107 0.707107 0 0" type="cylinder" rgba="0.1 0.1 0.1 1"/>
        </body>
      </body>
    </frame>
    <frame name="green_start" pos="0.8 -1.6 0">
      <body name="green/base" childclass="green/turtlebot4">
        <inertial pos="0.03 0 0.08" mass="3.745" diaginertia="0.057 0.057 0.051"/>
        <joint name="green/root" type="free"/>
        <geom name="green/hull" class="green/hull" size="0.171 0.168" pos="0 0 0.183"/>
        <geom name="green/caster" class="green/caster" pos="0.13 0 0.015"/>
        <geom name="green/rear_skid" class="green/caster" pos="-0.13 0 0.02"/>
        <geom name="green/base_shell" class="green/visual" size="0.171 0.0425" pos="0 0 0.0575" type="cylinder" rgba="0.85 0.85 0.85 1"/>
        <geom name="green/shelf" class="green/visual" size="0.16 0.004" pos="0 0 0.2" type="cylinder" rgba="0.15 0.15 0.15 1"/>
        <geom name="green/post_fl" class="green/visual" size="0.006 0.125" pos="0.09 0.09 0.225" type="cylinder" rgba="0.6 0.6 0.6 1"/>
        <geom name="green/post_fr" class="green/visual" size="0.006 0.125" pos="0.09 -0.09 0.225" type="cylinder" rgba="0.6 0.6 0.6 1"/>
        <geom name="green/post_bl" class="green/visual" size="0.006 0.125" pos="-0.09 0.09 0.225" type="cylinder" rgba="0.6 0.6 0.6 1"/>
        <geom name="green/post_br" class="green/visual" size="0.006 0.125" pos="-0.09 -0.09 0.225" type="cylinder" rgba="0.6 0.6 0.6 1"/>
        <geom name="green/lidar" class="green/visual" size="0.035 0.02" pos="0 0 0.12" type="cylinder" rgba="0.1 0.1 0.1 1"/>
        <geom name="green/top_plate" class="green/visual" size="0.16 0.004" pos="0 0 0.347" type="cylinder" rgba="0.15 0.15 0.15 1"/>
        <geom name="green/marker" class="green/visual" size="0.12 0.002" pos="0 0 0.353" type="cylinder" material="green/marker"/>
        <geom name="green/nose" class="green/visual" size="0.02 0.01 0.002" pos="0.14 0 0.353" type="box" rgba="1 1 1 1"/>
        <site name="green/center" pos="0 0 0.05"/>
        <body name="green/left_wheel" pos="0 0.1165 0.03575">
          <inertial pos="0 0 0" mass="0.1" diaginertia="4e-05 7e-05 4e-05"/>
          <joint name="green/left_wheel" class="green/wheel"/>
          <geom name="green/left_wheel" class="green/wheel"/>
          <geom name="green/left_tyre" class="green/visual" size="0.03575 0.009" quat="0.707107 0.707107 0 0" type="cylinder" rgba="0.1 0.1 0.1 1"/>
        </body>
        <body name="green/right_wheel" pos="0 -0.1165 0.03575">
          <inertial pos="0 0 0" mass="0.1" diaginertia="4e-05 7e-05 4e-05"/>
          <joint name="green/right_wheel" class="green/wheel"/>
          <geom name="green/right_wheel" class="green/wheel"/>
          <geom name="green/right_tyre" class="green/visual" size="0.03575 0.009" quat="0.707107 0.707107 0 0" type="cylinder" rgba="0.1 0.1 0.1 1"/>
        </body>
      </body>
    </frame>
    <frame name="yellow_start" pos="4 -1.6 0" quat="0 0 0 1">
      <body name="yellow/base" childclass="yellow/turtlebot4">
        <inertial pos="0.03 0 0.08" mass="3.745" diaginertia="0.057 0.057 0.051"/>
        <joint name="yellow/root" type="free"/>
        <geom name="yellow/hull" class="yellow/hull" size="0.171 0.168" pos="0 0 0.183"/>
        <geom name="yellow/caster" class="yellow/caster" pos="0.13 0 0.015"/>
        <geom name="yellow/rear_skid" class="yellow/caster" pos="-0.13 0 0.02"/>
        <geom name="yellow/base_shell" class="yellow/visual" size="0.171 0.0425" pos="0 0 0.0575" type="cylinder" rgba="0.85 0.85 0.85 1"/>
        <geom name="yellow/shelf" class="yellow/visual" size="0.16 0.004" pos="0 0 0.2" type="cylinder" rgba="0.15 0.15 0.15 1"/>
        <geom name="yellow/post_fl" class="yellow/visual" size="0.006 0.125" pos="0.09 0.09 0.225" type="cylinder" rgba="0.6 0.6 0.6 1"/>
        <geom name="yellow/post_fr" class="yellow/visual" size="0.006 0.125" pos="0.09 -0.09 0.225" type="cylinder" rgba="0.6 0.6 0.6 1"/>
        <geom name="yellow/post_bl" class="yellow/visual" size="0.006 0.125" pos="-0.09 0.09 0.225" type="cylinder" rgba="0.6 0.6 0.6 1"/>
        <geom name="yellow/post_br" class="yellow/visual" size="0.006 0.125" pos="-0.09 -0.09 0.225" type="cylinder" rgba="0.6 0.6 0.6 1"/>
        <geom name="yellow/lidar" class="yellow/visual" size="0.035 0.02" pos="0 0 0.12" type="cylinder" rgba="0.1 0.1 0.1 1"/>
        <geom name="yellow/top_plate" class="yellow/visual" size="0.16 0.004" pos="0 0 0.347" type="cylinder" rgba="0.15 0.15 0.15 1"/>
        <geom name="yellow/marker" class="yellow/visual" size="0.12 0.002" pos="0 0 0.353" type="cylinder" material="yellow/marker"/>
        <geom name="yellow/nose" class="yellow/visual" size="0.02 0.01 0.002" pos="0.14 0 0.353" type="box" rgba="1 1 1 1"/>
        <site name="yellow/center" pos="0 0 0.05"/>
        <body name="yellow/left_wheel" pos="0 0.1165 0.03575">
          <inertial pos="0 0 0" mass="0.1" diaginertia="4e-05 7e-05 4e-05"/>
          <joint name="yellow/left_wheel" class="yellow/wheel"/>
          <geom name="yellow/left_wheel" class="yellow/wheel"/>
          <geom name="yellow/left_tyre" class="yellow/visual" size="0.03575 0.009" quat="0.707107 0.707107 0 0" type="cylinder" rgba="0.1 0.1 0.1 1"/>
        </body>
        <body name="yellow/right_wheel" pos="0 -0.1165 0.03575">
          <inertial pos="0 0 0" mass="0.1" diaginertia="4e-05 7e-05 4e-05"/>
          <joint name="yellow/right_wheel" class="yellow/wheel"/>
          <geom name="yellow/right_wheel" class="yellow/wheel"/>
          <geom name="yellow/right_tyre" class="yellow/visual" size="0.03575 0.009" quat="0.707107 0.707107 0 0" type="cylinder" rgba="0.1 0.1 0.1 1"/>
        </body>
      </body>
    </frame>
  </worldbody>

  <actuator>
    <general name="red/left_wheel" class="red/turtlebot4" joint="red/left_wheel"/>
    <general name="red/right_wheel" class="red/turtlebot4" joint="red/right_wheel"/>
    <general name="blue/left_wheel" class="blue/turtlebot4" joint="blue/left_wheel"/>
    <general name="blue/right_wheel" class="blue/turtlebot4" joint="blue/right_wheel"/>
    <general name="green/left_wheel" class="green/turtlebot4" joint="green/left_wheel"/>
    <general name="green/right_wheel" class="green/turtlebot4" joint="green/right_wheel"/>
    <general name="yellow/left_wheel" class="yellow/turtlebot4" joint="yellow/left_wheel"/>
    <general name="yellow/right_wheel" class="yellow/turtlebot4" joint="yellow/right_wheel"/>
  </actuator>

  <sensor>
    <jointvel joint="red/left_wheel" name="red/left_wheel_vel"/>
    <jointvel joint="red/right_wheel" name="red/right_wheel_vel"/>
    <jointvel joint="blue/left_wheel" name="blue/left_wheel_vel"/>
    <jointvel joint="blue/right_wheel" name="blue/right_wheel_vel"/>
    <jointvel joint="green/left_wheel" name="green/left_wheel_vel"/>
    <jointvel joint="green/right_wheel" name="green/right_wheel_vel"/>
    <jointvel joint="yellow/left_wheel" name="yellow/left_wheel_vel"/>
    <jointvel joint="yellow/right_wheel" name="yellow/right_wheel_vel"/>
  </sensor>
</mujoco>
