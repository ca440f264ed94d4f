<!-- Sparse block stacking: a two-finger gripper moving in the vertical (y, z) plane above a table,
     and cubes that move in the same plane (slide y, slide z, hinge about x). nbdi.envs.stacking fills
     in the table's half-width (TABLE_HALF), the walls' positions and one body per block (BLOCKS). -->
<mujoco model="nbdi-stacking">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.008" integrator="implicitfast" cone="elliptic" impratio="5"/>
  <size memory="4M"/>
  <visual><global offwidth="640" offheight="480"/></visual>
  <asset>
    <texture name="sky" type="skybox" builtin="flat" rgb1="0.84 0.87 0.91" rgb2="0.84 0.87 0.91" width="8" height="8"/>
  </asset>
  <default>
    <geom solref="0.004 1" solimp="0.95 0.99 0.001" condim="4" friction="1.0 0.02 0.001"/>
    <default class="block">
      <geom type="box" size="0.04 0.04 0.04" mass="0.1" rgba="0.95 0.85 0.35 1"/>
    </default>
    <default class="finger">
      <geom type="box" size="0.03 0.008 0.04" mass="0.05" friction="1.5 0.05 0.001" rgba="0.2 0.3 0.6 1"/>
      <joint type="slide" axis="0 1 0" damping="2" armature="0.01"/>
    </default>
  </default>
  <worldbody>
    <light pos="0 0 2" dir="0 0 -1" directional="true"/>
    <!-- the table is drawn as a box and collides as a plane (cheaper contacts; the walls bound it) -->
    <geom name="table" type="box" pos="0 0 -0.05" size="0.3 TABLE_HALF 0.05" rgba="0.55 0.4 0.25 1" contype="0"
          conaffinity="0"/>
    <geom name="floor" type="plane" size="0 0 1" rgba="0 0 0 0"/>
    <geom name="wall_left" type="box" pos="0 -WALL_Y 0.4" size="0.3 0.01 0.45" rgba="0 0 0 0"/>
    <geom name="wall_right" type="box" pos="0 WALL_Y 0.4" size="0.3 0.01 0.45" rgba="0 0 0 0"/>
    <body name="gripper" pos="0 0 0" gravcomp="1">
      <joint name="grip_y" type="slide" axis="0 1 0" range="-GRIP_Y GRIP_Y" damping="5"/>
      <joint name="grip_z" type="slide" axis="0 0 1" range="0.09 0.8" damping="5"/>
      <geom name="palm" type="box" size="0.03 0.08 0.015" mass="0.5" rgba="0.2 0.3 0.6 1"/>
      <body name="finger_left" pos="0 -0.073 -0.055" gravcomp="1">
        <joint name="finger_left" class="finger" range="0 0.058"/>
        <geom name="finger_left" class="finger"/>
      </body>
      <body name="finger_right" pos="0 0.073 -0.055" gravcomp="1">
        <joint name="finger_right" class="finger" range="-0.058 0"/>
        <geom name="finger_right" class="finger"/>
      </body>
    </body>
BLOCKS
  </worldbody>
  <actuator>
    <velocity name="move_y" joint="grip_y" kv="60" ctrlrange="-0.6 0.6" forcerange="-40 40"/>
    <velocity name="move_z" joint="grip_z" kv="60" ctrlrange="-0.6 0.6" forcerange="-40 40"/>
    <position name="squeeze_left" joint="finger_left" kp="300" ctrlrange="0 0.058" forcerange="-8 8"/>
    <position name="squeeze_right" joint="finger_right" kp="300" ctrlrange="-0.058 0" forcerange="-8 8"/>
  </actuator>
</mujoco>
