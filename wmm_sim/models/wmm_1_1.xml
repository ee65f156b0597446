<!--
  Type (1,1) wheeled mobile manipulator: car-like tricycle (two fixed rear wheels on a common axle, one centred
  steerable drive wheel in front at the wheelbase L = 0.60 m), and the planar two-link arm of wmm_2_0.xml on
  vertical joint axes mounted over the front steering axis, (x_b, y_b) = (0.60, 0.00) m.

  Single source of truth for this robot's kinematics and inertia: Pinocchio builds the controller's model and
  the exact-model plant from this file, and MuJoCo simulates it (wmm_sim.plant, marked <text name="wmm_mujoco"
  data="yes"/>): the contact geoms below carry no inertia. Every body carries an explicit <inertial>.

  Frames: world z up. The chassis body origin is P_o, the midpoint of the rear axle at wheel-centre height;
  body x forward, y to the left. Units: m, kg, kg m^2, N m, s.
  Kinematics (Campion type (1,1)): the rear wheels forbid sideways motion of P_o (u_y = 0); the front wheel's
  sliding constraint -sin g u_x + cos g (u_y + L omega) = 0 gives omega = u_x tan g / L. With eta = the front
  wheel's rolling speed v_f: Q(g) = [cos g, 0]^T, b(g) = sin g / L (smooth for every g).
  Spin rates (r = 0.10 m): front psi_dot = v_f / r; rear wheels at (0, +/-0.25): psi_dot = (v_f cos g -/+ 0.25 v_f sin g / L) / r.
  Driven: the front wheel's spin and its steering (B_v = diag(1/r, 1), invertible everywhere); the rear wheels are passive.
  With the arm base on the steering axis (x_b = L), det J = a_x = sum_j l_dj cos(Theta_j) for every g: J is regular
  unless the desired arm points sideways (a_x = 0).
  Numbers:
    chassis      20.0 kg, 0.80 x 0.44 x 0.15 m box centred 0.30 m ahead of P_o (COM 0.30, 0, 0.05)
    steer fork   1.0 kg; steering drive armature 0.20 kg m^2 (reflected rotor inertia, read by MuJoCo and Pinocchio); wheels r = 0.10 m, 1.0 kg (disc: I_spin = m r^2 / 2), rear track 0.50 m
    arm          as wmm_2_0.xml: l_1 = 0.514 m (2.0 kg), l_2 = 0.362 m (1.2 kg), drive armature 0.20 / 0.10 kg m^2
    viscous friction (D_a): 0.05 N m s/rad on the wheels, 0.10 on the steering and the arm joints
    wheel contact  a sphere of the wheel radius per conventional wheel (one contact point under the wheel centre,
                 in its mid-plane: the rolling point of the no-slip model; for a steered wheel it lies on the
                 steering axis, so steering meets no scrub torque, as in the model); the cylinder is visual only
                 (its two rim contacts would scrub)
    contacts     mu = 1 (rubber on concrete), solref 4 ms, solimp 0.99-0.999 (as wmm_2_0.xml); casters are
                 frictionless spheres, priority="1" makes their condim="1" win over the floor's condim 3
    anti-tip     two frictionless spheres at (0.55, +/-0.20), 1 mm above the floor: they catch a roll over the
                 front wheel's edges of the support triangle (MuJoCo contact only; never touched in type_1_1.yaml)
-->
<mujoco model="wmm_1_1">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="0.0005" integrator="implicitfast" gravity="0 0 -9.81"/>
  <default>
    <geom contype="1" conaffinity="1" condim="3" friction="1.0 0.005 0.0001" solref="0.004 1" solimp="0.99 0.999 0.001"/>
    <joint armature="0"/>
  </default>
  <custom>
    <text name="wmm_platform" data="1_1"/>
    <text name="wmm_mujoco" data="yes"/>   <!-- a faithful MuJoCo contact model: plant mujoco allowed -->
  </custom>
  <worldbody>
    <light pos="0 0 5" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="50 50 0.1" rgba="0.8 0.8 0.8 1"/>
    <body name="chassis" pos="0 0 0.1">
      <freejoint name="base"/>
      <inertial pos="0.30 0 0.05" mass="20.0" diaginertia="0.36 1.1042 1.3894"/>
      <geom name="chassis_box" type="box" pos="0.30 0 0.075" size="0.40 0.22 0.075" contype="0" conaffinity="0" rgba="0.8 0.3 0.2 1"/>
      <geom name="antitip_left" type="sphere" pos="0.55 0.20 -0.049" size="0.05" condim="1" priority="1" rgba="0.3 0.3 0.3 1"/>
      <geom name="antitip_right" type="sphere" pos="0.55 -0.20 -0.049" size="0.05" condim="1" priority="1" rgba="0.3 0.3 0.3 1"/>
      <body name="wheel_rear_left_link" pos="0 0.25 0">
        <joint name="wheel_rear_left" type="hinge" axis="0 1 0" damping="0.05"/>
        <inertial pos="0 0 0" mass="1.0" diaginertia="0.0026333 0.005 0.0026333"/>
        <geom name="wheel_rear_left_geom" type="sphere" size="0.1" group="3" rgba="0.1 0.1 0.1 0.3"/>
        <geom name="wheel_rear_left_visual" type="cylinder" size="0.1 0.02" quat="0.70710678 0.70710678 0 0" contype="0" conaffinity="0" rgba="0.1 0.1 0.1 1"/>
      </body>
      <body name="wheel_rear_right_link" pos="0 -0.25 0">
        <joint name="wheel_rear_right" type="hinge" axis="0 1 0" damping="0.05"/>
        <inertial pos="0 0 0" mass="1.0" diaginertia="0.0026333 0.005 0.0026333"/>
        <geom name="wheel_rear_right_geom" type="sphere" size="0.1" group="3" rgba="0.1 0.1 0.1 0.3"/>
        <geom name="wheel_rear_right_visual" type="cylinder" size="0.1 0.02" quat="0.70710678 0.70710678 0 0" contype="0" conaffinity="0" rgba="0.1 0.1 0.1 1"/>
      </body>
      <body name="steer_front_link" pos="0.60 0 0">
        <joint name="steer_front" type="hinge" axis="0 0 1" damping="0.10" armature="0.20"/>
        <inertial pos="0 0 0" mass="1.0" diaginertia="0.004 0.004 0.006"/>
        <body name="wheel_front_link" pos="0 0 0">
          <joint name="wheel_front" type="hinge" axis="0 1 0" damping="0.05"/>
          <inertial pos="0 0 0" mass="1.0" diaginertia="0.0026333 0.005 0.0026333"/>
          <geom name="wheel_front_geom" type="sphere" size="0.1" group="3" rgba="0.1 0.1 0.1 0.3"/>
          <geom name="wheel_front_visual" type="cylinder" size="0.1 0.02" quat="0.70710678 0.70710678 0 0" contype="0" conaffinity="0" rgba="0.1 0.1 0.1 1"/>
        </body>
      </body>
      <body name="link1" pos="0.60 0 0.175">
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
  <actuator>
    <motor name="wheel_front" joint="wheel_front" ctrlrange="-20 20"/>
    <motor name="steer_front" joint="steer_front" ctrlrange="-20 20"/>
    <motor name="arm_joint1" joint="arm_joint1" ctrlrange="-20 20"/>
    <motor name="arm_joint2" joint="arm_joint2" ctrlrange="-20 20"/>
  </actuator>
</mujoco>
