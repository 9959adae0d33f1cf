<!-- certify Reacher tower destacking: a planar two-link arm between a source and a target stack.

     The arm moves in MuJoCo's x-z plane (our (x, y): x to the right, y = MuJoCo z up).
     Both hinges turn about -y, so a positive joint angle turns counter-clockwise as seen
     by the camera "side". Link lengths, the base height and the boxes are set from
     ReacherParams in certify/envs/reacher.py (MjSpec): the numbers here are the defaults.
     Collision bits: arm links contype 2 / conaffinity 1, obstacles (floor, stacked boxes)
     contype 1 / conaffinity 2, so the only contacts MuJoCo reports are arm-obstacle ones.
     The joints are position-driven (the env writes qpos and calls mj_forward): MuJoCo
     gives forward kinematics, contacts and pictures. -->
<mujoco model="certify_reacher_tower">
  <compiler angle="radian"/>
  <option timestep="0.05" gravity="0 0 0"/>
  <visual>
    <global offwidth="640" offheight="480"/>
    <headlight ambient="0.5 0.5 0.5" diffuse="0.4 0.4 0.4"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.92 0.92 0.92" rgb2="0.85 0.85 0.85" width="64" height="64"/>
    <material name="grid" texture="grid" texrepeat="8 8"/>
  </asset>
  <worldbody>
    <camera name="side" pos="0 -1.9 0.4" xyaxes="1 0 0 0 0 1" fovy="45"/>
    <geom name="floor" type="plane" size="1 1 0.01" material="grid" contype="1" conaffinity="2"/>
    <geom name="pedestal" type="box" pos="0 0 0.075" size="0.03 0.03 0.075" rgba="0.4 0.4 0.4 1"
          contype="0" conaffinity="0"/>
    <site name="goal" type="box" pos="0.3 0 0.08" size="0.02 0.045 0.015" rgba="0.1 0.8 0.2 0.35"/>
    <body name="link1" pos="0 0 0.15">
      <joint name="shoulder" type="hinge" axis="0 -1 0"/>
      <geom name="link1" type="capsule" fromto="0 0 0 0.35 0 0" size="0.012" rgba="0.2 0.4 0.8 1"
            contype="2" conaffinity="1"/>
      <body name="link2" pos="0.35 0 0">
        <joint name="elbow" type="hinge" axis="0 -1 0"/>
        <geom name="link2" type="capsule" fromto="0 0 0 0.35 0 0" size="0.012" rgba="0.2 0.6 0.9 1"
              contype="2" conaffinity="1"/>
        <site name="fingertip" pos="0.35 0 0" size="0.015" rgba="0.9 0.2 0.2 1"/>
      </body>
    </body>
    <!-- the box being carried: drawn under the fingertip, never in contact (see reacher.py) -->
    <body name="carried" mocap="true" pos="0 0 -1">
      <geom name="carried" type="box" size="0.04 0.04 0.02" rgba="0.95 0.6 0.1 1" contype="0" conaffinity="0"/>
    </body>
  </worldbody>
</mujoco>
