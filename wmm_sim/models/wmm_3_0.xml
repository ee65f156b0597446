<!--
  Type (3,0) wheeled mobile manipulator: omnidirectional chassis on three Swedish 90-degree (omni) wheels
  at 120 degrees, and the planar two-link arm of wmm_2_0.xml on vertical joint axes at (x_b, y_b) = (0.10, 0.00) m.

  Single source of truth for this robot's kinematics and inertia: Pinocchio builds the controller's model and
  the exact-model plant from this file, and MuJoCo simulates it (wmm_sim.plant, marked <text name="wmm_mujoco"
  data="yes"/>): the contact geoms and pairs below carry no inertia. Every body carries an explicit <inertial>.

  Frames: world z up. The chassis body origin is P_o, the platform centre at wheel-centre height; body x
  forward, y to the left. Units: m, kg, kg m^2, N m, s.
  Kinematics (Campion type (3,0), no sliding constraint): eta = [u_x, u_y, omega] is the chassis twist in its own
  frame, Q = [I2 0], b = [0, 0, 1]. Wheel i sits at c_i = R [cos a_i, sin a_i] (R = 0.25 m, a_i = 60, 180, 300 deg)
  with its spin axis radial; it rolls along f_i = [sin a_i, -cos a_i], so its spin rate is
      psi_dot_i = f_i . (u + omega z x c_i) / r = (sin a_i u_x - cos a_i u_y - R omega) / r      (r = 0.08 m),
  and the rollers absorb the velocity along the axis. The three rows are independent: B_a = S^T E_act is
  invertible for every configuration. Joint names wheel_omni_* mark Swedish wheels (no sliding constraint).
  Numbers:
    chassis      18.0 kg, 0.50 x 0.50 x 0.15 m box, COM 0.05 m above P_o
    omni wheels  r = 0.08 m, 0.8 kg each (disc: I_spin = m r^2 / 2), all three driven
    arm          as wmm_2_0.xml: l_1 = 0.514 m (2.0 kg), l_2 = 0.362 m (1.2 kg), drive armature 0.20 / 0.10 kg m^2
    viscous friction (D_a): 0.05 N m s/rad on the wheels, 0.10 on the arm joints
    omni contact each Swedish wheel touches the floor through an explicit <pair> with a capsule of the wheel radius
                 along its axle (half-length 10 um: one contact point; MuJoCo aligns a capsule-plane contact's
                 first tangent with the capsule axis), friction 0 (MuJoCo's minimum, 1e-5) along the axle and 1
                 along the rolling direction: ideal free, massless rollers, the controller's Swedish-wheel model.
                 cone="elliptic": the pyramidal cone is unstable with so anisotropic a friction. Known artefact:
                 at rest under zero torque the unpowered wheels chatter (up to ~0.05 rad/s, chassis ~1 cm/s
                 spikes; the chassis is neutrally stable in the plane on free rollers); under control it is
                 negligible (rolling slip ~1e-4 m/s RMS). A roller friction of 0.01 removes the chatter but
                 makes v-dot disagree with (3) by 3 % (median) / 10-19 % (max): not used.
    anti-tip     three frictionless spheres r = 0.04 m at 0.20 m towards the support triangle's edges (0, 120, 240 deg),
                 1 mm above the floor: the arm reaches 0.97 m, the triangle's inradius is 0.125 m (MuJoCo only;
                 type_3_0.yaml touches them for ~40 ms of its torque-saturated start); priority="1" makes their
                 condim="1" win over the floor's condim 3; solref 4 ms, solimp 0.99-0.999 as wmm_2_0.xml
-->
<mujoco model="wmm_3_0">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="0.0005" integrator="implicitfast" cone="elliptic" gravity="0 0 -9.81"/>
  <default>
    <geom contype="1" conaffinity="1" condim="3" friction="1.0 0.005 0.0001" solref="0.004 1" solimp="0.99 0.999 0.001"/>
    <joint armature="0"/>
  </default>
  <custom>
    <text name="wmm_platform" data="3_0"/>
    <text name="wmm_mujoco" data="yes"/>   <!-- a faithful MuJoCo contact model: plant mujoco allowed -->
  </custom>
  <worldbody>
    <light pos="0 0 5" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="50 50 0.1" rgba="0.8 0.8 0.8 1"/>
    <body name="chassis" pos="0 0 0.08">
      <freejoint name="base"/>
      <inertial pos="0 0 0.05" mass="18.0" diaginertia="0.40875 0.40875 0.75"/>
      <geom name="chassis_box" type="box" pos="0 0 0.075" size="0.25 0.25 0.075" contype="0" conaffinity="0" rgba="0.2 0.6 0.3 1"/>
      <geom name="antitip_1" type="sphere" pos="0.20 0 -0.039" size="0.04" condim="1" priority="1" rgba="0.3 0.3 0.3 1"/>
      <geom name="antitip_2" type="sphere" pos="-0.10 0.17320508 -0.039" size="0.04" condim="1" priority="1" rgba="0.3 0.3 0.3 1"/>
      <geom name="antitip_3" type="sphere" pos="-0.10 -0.17320508 -0.039" size="0.04" condim="1" priority="1" rgba="0.3 0.3 0.3 1"/>
      <!-- body x radial (rotation a_i about z); spin axis = body x -->
      <body name="wheel_omni_1_link" pos="0.125 0.21650635095 0" quat="0.86602540378 0 0 0.5">
        <joint name="wheel_omni_1" type="hinge" axis="1 0 0" damping="0.05"/>
        <inertial pos="0 0 0" mass="0.8" diaginertia="0.00256 0.0014133 0.0014133"/>
        <geom name="wheel_omni_1_roll" type="capsule" size="0.08 0.00001" quat="0.70710678 0 0.70710678 0" contype="0" conaffinity="0" group="3" rgba="0.1 0.1 0.1 0.3"/>
        <geom name="wheel_omni_1_geom" type="cylinder" size="0.08 0.02" quat="0.70710678 0 0.70710678 0" contype="0" conaffinity="0" rgba="0.1 0.1 0.1 1"/>
      </body>
      <body name="wheel_omni_2_link" pos="-0.25 0 0" quat="0 0 0 1">
        <joint name="wheel_omni_2" type="hinge" axis="1 0 0" damping="0.05"/>
        <inertial pos="0 0 0" mass="0.8" diaginertia="0.00256 0.0014133 0.0014133"/>
        <geom name="wheel_omni_2_roll" type="capsule" size="0.08 0.00001" quat="0.70710678 0 0.70710678 0" contype="0" conaffinity="0" group="3" rgba="0.1 0.1 0.1 0.3"/>
        <geom name="wheel_omni_2_geom" type="cylinder" size="0.08 0.02" quat="0.70710678 0 0.70710678 0" contype="0" conaffinity="0" rgba="0.1 0.1 0.1 1"/>
      </body>
      <body name="wheel_omni_3_link" pos="0.125 -0.21650635095 0" quat="0.86602540378 0 0 -0.5">
        <joint name="wheel_omni_3" type="hinge" axis="1 0 0" damping="0.05"/>
        <inertial pos="0 0 0" mass="0.8" diaginertia="0.00256 0.0014133 0.0014133"/>
        <geom name="wheel_omni_3_roll" type="capsule" size="0.08 0.00001" quat="0.70710678 0 0.70710678 0" contype="0" conaffinity="0" group="3" rgba="0.1 0.1 0.1 0.3"/>
        <geom name="wheel_omni_3_geom" type="cylinder" size="0.08 0.02" quat="0.70710678 0 0.70710678 0" contype="0" conaffinity="0" rgba="0.1 0.1 0.1 1"/>
      </body>
      <body name="link1" pos="0.10 0 0.175">
        <joint name="arm_joint1" type="hinge" axis="0 0 1" damping="0.10" armature="0.2"/>
        <inertial pos="0.257 0 0" mass="2.0" diaginertia="0.0005 0.044033 0.044033"/>
        <geom name="link1_geom" type="capsule" fromto="0 0 0 0.514 0 0" size="0.025" contype="0" conaffinity="0" rgba="0.9 0.5 0.1 1"/>
        <body name="link2" pos="0.514 0 0.06">
          <joint name="arm_joint2" type="hinge" axis="0 0 1" damping="0.10" armature="0.1"/>
          <inertial pos="0.181 0 0" mass="1.2" diaginertia="0.0003 0.013104 0.013104"/>
          <geom name="link2_geom" type="capsule" fromto="0 0 0 0.362 0 0" size="0.02" contype="0" conaffinity="0" rgba="0.9 0.7 0.1 1"/>
          <site name="end_effector" pos="0.362 0 0" size="0.02"/>
        </body>
      </body>
    </body>
  </worldbody>
  <contact>   <!-- omni wheels: friction 1 along the rolling direction, none along the axle (free rollers) -->
      <pair name="wheel_omni_1_floor" geom1="floor" geom2="wheel_omni_1_roll" condim="3" friction="0 1.0 0 0 0" solref="0.004 1" solimp="0.99 0.999 0.001"/>
      <pair name="wheel_omni_2_floor" geom1="floor" geom2="wheel_omni_2_roll" condim="3" friction="0 1.0 0 0 0" solref="0.004 1" solimp="0.99 0.999 0.001"/>
      <pair name="wheel_omni_3_floor" geom1="floor" geom2="wheel_omni_3_roll" condim="3" friction="0 1.0 0 0 0" solref="0.004 1" solimp="0.99 0.999 0.001"/>
  </contact>
  <actuator>
    <motor name="wheel_omni_1" joint="wheel_omni_1" ctrlrange="-20 20"/>
    <motor name="wheel_omni_2" joint="wheel_omni_2" ctrlrange="-20 20"/>
    <motor name="wheel_omni_3" joint="wheel_omni_3" ctrlrange="-20 20"/>
    <motor name="arm_joint1" joint="arm_joint1" ctrlrange="-20 20"/>
    <motor name="arm_joint2" joint="arm_joint2" ctrlrange="-20 20"/>
  </actuator>
</mujoco>
