<!--
  Type (2,1) wheeled mobile manipulator: one centred steerable drive wheel at the front, two Swedish 90-degree
  (omni) wheels at the rear, and the planar two-link arm of wmm_2_0.xml on vertical joint axes mounted on the
  steering axis, (x_b, y_b) = (0.00, 0.00) m.

  Single source of truth for this robot's kinematics and inertia: Pinocchio builds the controller's model and
  the exact-model plant from this file, and MuJoCo simulates it (wmm_sim.plant, marked <text name="wmm_mujoco"
  data="yes"/>): the contact geoms and pairs below carry no inertia. Every body carries an explicit <inertial>.

  Frames: world z up. The chassis body origin is P_o, the centre of the steered wheel (on its steering axis) at
  wheel-centre height; body x forward, y to the left. Units: m, kg, kg m^2, N m, s.
  Kinematics (Campion type (2,1)): the only sliding constraint is the steered wheel's, so P_o moves along the
  wheel's heading gamma and the chassis turns freely: eta = [v, omega], Q(gamma) = [[cos g, 0], [sin g, 0]],
  b = [0, 1]. (Campion's castor wheels are replaced by omni wheels: neither adds a sliding constraint.)
  Spin rates (r = 0.10 m): steered wheel psi_dot = v / r; rear omni wheel at (-0.50, -/+0.25) rolling along x:
  psi_dot = (v cos g +/- 0.25 omega) / r. Driven: the steered wheel's spin, its steering, the right rear omni wheel:
  B_v = [[1, cos g], [0, 0.25]] / r on eta, det = 0.25 / r^2 for every gamma (B_a invertible everywhere).
  J is singular where the wheel heading is perpendicular to d (P_R cannot move across it):
  d . [cos g, sin g] = 0, i.e. g = atan2(d_y, d_x) - pi/2 (= -0.464 rad for theta_d = (pi/4, pi/4)).
  Numbers:
    chassis      20.0 kg, 0.70 x 0.44 x 0.15 m box centred 0.30 m behind P_o (COM -0.30, 0, 0.05)
    steer fork   1.0 kg; steering drive armature 0.20 kg m^2 (reflected rotor inertia, read by MuJoCo and Pinocchio); wheels r = 0.10 m, 1.0 kg (disc: I_spin = m r^2 / 2)
    arm          as wmm_2_0.xml: l_1 = 0.514 m (2.0 kg), l_2 = 0.362 m (1.2 kg), drive armature 0.20 / 0.10 kg m^2
    viscous friction (D_a): 0.05 N m s/rad on the wheels, 0.10 on the steering and the arm joints
    wheel contact  a sphere of the wheel radius per conventional wheel (one contact point under the wheel centre,
                 in its mid-plane: the rolling point of the no-slip model; for a steered wheel it lies on the
                 steering axis, so steering meets no scrub torque, as in the model); the cylinder is visual only
                 (its two rim contacts would scrub)
    contacts     mu = 1 (rubber on concrete), solref 4 ms, solimp 0.99-0.999 (as wmm_2_0.xml); casters are
                 frictionless spheres, priority="1" makes their condim="1" win over the floor's condim 3
    omni contact each Swedish wheel touches the floor through an explicit <pair> with a capsule of the wheel radius
                 along its axle (half-length 10 um: one contact point; MuJoCo aligns a capsule-plane contact's
                 first tangent with the capsule axis), friction 0 (MuJoCo's minimum, 1e-5) along the axle and 1
                 along the rolling direction: ideal free, massless rollers, the controller's Swedish-wheel model.
                 cone="elliptic": the pyramidal cone is unstable with so anisotropic a friction. Known artefact:
                 at rest under zero torque the unpowered wheels chatter (up to ~0.05 rad/s, chassis ~1 cm/s
                 spikes; the chassis is neutrally stable in the plane on free rollers); under control it is
                 negligible (rolling slip ~1e-4 m/s RMS). A roller friction of 0.01 removes the chatter but
                 makes v-dot disagree with (3) by 3 % (median) / 10-19 % (max): not used.
    anti-tip     two frictionless spheres at (0, +/-0.20), 1 mm above the floor, beside the single front wheel
-->
<mujoco model="wmm_2_1">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="0.0005" integrator="implicitfast" cone="elliptic" gravity="0 0 -9.81"/>
  <default>
    <geom contype="1" conaffinity="1" condim="3" friction="1.0 0.005 0.0001" solref="0.004 1" solimp="0.99 0.999 0.001"/>
    <joint armature="0"/>
  </default>
  <custom>
    <text name="wmm_platform" data="2_1"/>
    <text name="wmm_mujoco" data="yes"/>   <!-- a faithful MuJoCo contact model: plant mujoco allowed -->
  </custom>
  <worldbody>
    <light pos="0 0 5" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="50 50 0.1" rgba="0.8 0.8 0.8 1"/>
    <body name="chassis" pos="0 0 0.1">
      <freejoint name="base"/>
      <inertial pos="-0.30 0 0.05" mass="20.0" diaginertia="0.36 0.8542 1.1394"/>
      <geom name="chassis_box" type="box" pos="-0.30 0 0.075" size="0.35 0.22 0.075" contype="0" conaffinity="0" rgba="0.6 0.3 0.8 1"/>
      <geom name="antitip_left" type="sphere" pos="0.0 0.20 -0.049" size="0.05" condim="1" priority="1" rgba="0.3 0.3 0.3 1"/>
      <geom name="antitip_right" type="sphere" pos="0.0 -0.20 -0.049" size="0.05" condim="1" priority="1" rgba="0.3 0.3 0.3 1"/>
      <body name="steer_front_link" pos="0 0 0">
        <joint name="steer_front" type="hinge" axis="0 0 1" damping="0.10" armature="0.20"/>
        <inertial pos="0 0 0" mass="1.0" diaginertia="0.004 0.004 0.006"/>
        <body name="wheel_front_link" pos="0 0 0">
          <joint name="wheel_front" type="hinge" axis="0 1 0" damping="0.05"/>
          <inertial pos="0 0 0" mass="1.0" diaginertia="0.0026333 0.005 0.0026333"/>
          <geom name="wheel_front_geom" type="sphere" size="0.1" group="3" rgba="0.1 0.1 0.1 0.3"/>
          <geom name="wheel_front_visual" type="cylinder" size="0.1 0.02" quat="0.70710678 0.70710678 0 0" contype="0" conaffinity="0" rgba="0.1 0.1 0.1 1"/>
        </body>
      </body>
      <body name="wheel_omni_left_link" pos="-0.50 0.25 0">
        <joint name="wheel_omni_left" type="hinge" axis="0 1 0" damping="0.05"/>
        <inertial pos="0 0 0" mass="1.0" diaginertia="0.0026333 0.005 0.0026333"/>
        <geom name="wheel_omni_left_roll" type="capsule" size="0.1 0.00001" quat="0.70710678 0.70710678 0 0" contype="0" conaffinity="0" group="3" rgba="0.1 0.1 0.1 0.3"/>
        <geom name="wheel_omni_left_geom" type="cylinder" size="0.1 0.02" quat="0.70710678 0.70710678 0 0" contype="0" conaffinity="0" rgba="0.1 0.1 0.1 1"/>
      </body>
      <body name="wheel_omni_right_link" pos="-0.50 -0.25 0">
        <joint name="wheel_omni_right" type="hinge" axis="0 1 0" damping="0.05"/>
        <inertial pos="0 0 0" mass="1.0" diaginertia="0.0026333 0.005 0.0026333"/>
        <geom name="wheel_omni_right_roll" type="capsule" size="0.1 0.00001" quat="0.70710678 0.70710678 0 0" contype="0" conaffinity="0" group="3" rgba="0.1 0.1 0.1 0.3"/>
        <geom name="wheel_omni_right_geom" type="cylinder" size="0.1 0.02" quat="0.70710678 0.70710678 0 0" contype="0" conaffinity="0" rgba="0.1 0.1 0.1 1"/>
      </body>
      <body name="link1" pos="0.00 0 0.175">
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
      <pair name="wheel_omni_left_floor" geom1="floor" geom2="wheel_omni_left_roll" condim="3" friction="0 1.0 0 0 0" solref="0.004 1" solimp="0.99 0.999 0.001"/>
      <pair name="wheel_omni_right_floor" geom1="floor" geom2="wheel_omni_right_roll" condim="3" friction="0 1.0 0 0 0" solref="0.004 1" solimp="0.99 0.999 0.001"/>
  </contact>
  <actuator>
    <motor name="wheel_front" joint="wheel_front" ctrlrange="-20 20"/>
    <motor name="steer_front" joint="steer_front" ctrlrange="-20 20"/>
    <motor name="wheel_omni_right" joint="wheel_omni_right" ctrlrange="-20 20"/>
    <motor name="arm_joint1" joint="arm_joint1" ctrlrange="-20 20"/>
    <motor name="arm_joint2" joint="arm_joint2" ctrlrange="-20 20"/>
  </actuator>
</mujoco>
