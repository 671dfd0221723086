<!-- The arena: a floor large enough for the chases, lights and a fixed top camera. The two cars
     (models/car.xml, as "pursuer" and "evader") are attached by pe_mujoco.core.scene.arena_mjcf.
     The floor's sliding friction is 0: MuJoCo takes the larger of two geoms' coefficients, so
     the tyre-floor coefficient is the wheels' own (physics.friction, per car editable). -->
<mujoco model="pursuit_evasion">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.02" integrator="implicitfast" cone="elliptic" impratio="1"/>
  <visual>
    <global offwidth="1920" offheight="1080"/>
    <quality shadowsize="2048"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.32 0.36 0.4" rgb2="0.27 0.31 0.35" width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="100 100" reflectance="0.05"/>
  </asset>
  <worldbody>
    <light name="sun" pos="0 0 30" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="200 200 0.1" material="grid" contype="1" conaffinity="2" condim="3" friction="0 0.005 0.0001"/>
    <camera name="top" pos="6 6 40" xyaxes="1 0 0 0 1 0"/>
  </worldbody>
</mujoco>
