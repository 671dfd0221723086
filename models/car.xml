<!-- One car-like robot: a chassis on a free joint, front wheels steered by two position servos
     (the task maps one steering angle to exact Ackermann angles), rear wheels driven through a
     differential (a fixed tendon over both rear spins) by a velocity servo commanded in m/s.
     Frame: origin at the centre of the rear axle (site "reference"), x forward, wheelbase 1.0 m,
     track 0.8 m, wheel radius 0.2 m. Collision wheels are spheres (point contacts); the
     cylinders are visual only. The values here are the paper's defaults: pe_mujoco.core.scene
     sets the wheelbase (knuckle and chassis placement), chassis mass, tyre friction, servo
     gains, the drive's ctrlrange (always covering the car's speed) and force limit from the
     run's GameConfig and PhysicsConfig. -->
<mujoco model="car">
  <compiler angle="radian" autolimits="true"/>
  <default>
    <default class="car">
      <geom contype="2" conaffinity="1" condim="3" friction="1.2 0.005 0.0001"/>
      <joint damping="0.01" armature="0.01"/>
      <default class="wheel_collision">
        <geom type="sphere" size="0.2" mass="1.5" group="3"/>
      </default>
      <default class="wheel_visual">
        <geom type="cylinder" size="0.2 0.06" euler="1.5707963 0 0" contype="0" conaffinity="0" mass="0" rgba="0.15 0.15 0.15 1"/>
      </default>
      <default class="spin">
        <joint type="hinge" axis="0 1 0" damping="0.001"/>
      </default>
      <default class="steer">
        <joint type="hinge" axis="0 0 1" range="-1.45 1.45" damping="0.5" armature="0.02"/>
      </default>
    </default>
  </default>
  <worldbody>
    <body name="chassis" childclass="car" pos="0 0 0.2">
      <camera name="chase" mode="fixed" pos="-4.5 0 2.0" xyaxes="0 -1 0 0.4 0 0.92" fovy="55"/>
      <geom name="body" type="box" size="0.75 0.32 0.12" pos="0.5 0 0.2" mass="20" rgba="0.8 0.2 0.2 1" contype="0" conaffinity="0"/>
      <geom name="nose" type="box" size="0.1 0.2 0.06" pos="1.3 0 0.22" mass="0.5" rgba="0.95 0.95 0.95 1" contype="0" conaffinity="0"/>
      <site name="reference" pos="0 0 0" size="0.05" rgba="1 1 0 1"/>
      <body name="rear_left_wheel" pos="0 0.4 0">
        <joint name="rear_left_spin" class="spin"/>
        <geom name="rear_left_contact" class="wheel_collision"/>
        <geom name="rear_left_visual" class="wheel_visual"/>
      </body>
      <body name="rear_right_wheel" pos="0 -0.4 0">
        <joint name="rear_right_spin" class="spin"/>
        <geom name="rear_right_contact" class="wheel_collision"/>
        <geom name="rear_right_visual" class="wheel_visual"/>
      </body>
      <body name="front_left_knuckle" pos="1.0 0.4 0">
        <joint name="front_left_steer" class="steer"/>
        <geom name="front_left_knuckle" type="sphere" size="0.03" mass="0.2" contype="0" conaffinity="0"/>
        <body name="front_left_wheel">
          <joint name="front_left_spin" class="spin"/>
          <geom name="front_left_contact" class="wheel_collision"/>
          <geom name="front_left_visual" class="wheel_visual"/>
        </body>
      </body>
      <body name="front_right_knuckle" pos="1.0 -0.4 0">
        <joint name="front_right_steer" class="steer"/>
        <geom name="front_right_knuckle" type="sphere" size="0.03" mass="0.2" contype="0" conaffinity="0"/>
        <body name="front_right_wheel">
          <joint name="front_right_spin" class="spin"/>
          <geom name="front_right_contact" class="wheel_collision"/>
          <geom name="front_right_visual" class="wheel_visual"/>
        </body>
      </body>
    </body>
  </worldbody>
  <tendon>
    <fixed name="rear_differential">
      <joint joint="rear_left_spin" coef="0.5"/>
      <joint joint="rear_right_spin" coef="0.5"/>
    </fixed>
  </tendon>
  <actuator>
    <position name="front_left_steer" joint="front_left_steer" kp="200" kv="12" ctrlrange="-1.45 1.45"/>
    <position name="front_right_steer" joint="front_right_steer" kp="200" kv="12" ctrlrange="-1.45 1.45"/>
    <!-- gear = wheel radius: the actuator's velocity is the rear axle's ground speed in m/s -->
    <velocity name="drive" tendon="rear_differential" gear="0.2" kv="2000" ctrlrange="-3 3"/>
  </actuator>
  <sensor>
    <framepos name="reference_pos" objtype="site" objname="reference"/>
    <framexaxis name="heading" objtype="site" objname="reference"/>
  </sensor>
</mujoco>
