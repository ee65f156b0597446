<!--
  Type (2,0) wheeled mobile manipulator (paper Fig. 4): differential-drive chassis, a passive
  ball caster, and a planar two-link arm on vertical joint axes at (x_b, y_b) = (0.20, 0.00) m.

  Single source of truth for this robot: MuJoCo simulates this file (wmm_sim.plant) and Pinocchio
  builds the controller's model from it (wmm_control.model.dynamics). Every body carries an explicit
  <inertial> so both engines read identical numbers (no inertia-from-geometry).

  Frames: world z up. The chassis body origin is P_o, the midpoint of the wheel axle at wheel-centre
  height; body x forward, y to the left. Units: m, kg, kg m^2, N m, s.
  Numbers (the paper takes them from its ref. [40], which we do not have) and why:
    chassis      20.0 kg, 0.60 x 0.44 x 0.15 m box, COM 0.10 m behind the axle (battery/caster side)
    wheels       r = 0.10 m, track 2b = 0.50 m, 1.0 kg each (solid disc: I_spin = m r^2 / 2)
    ball caster  frictionless sphere r = 0.05 m, 0.45 m behind the axle (mass lumped into chassis);
                 priority="1" makes its condim="1" win over the floor's condim 3 (else it drags with mu = 1)
    anti-tip     frictionless sphere r = 0.05 m, 0.18 m ahead of the axle, 1 mm above the floor: the COM
                 (x ~ -0.02 m with the arm at theta_d) is nearly above the axle, so braking harder than
                 ~1.3 m/s^2 would tip the chassis forward; this caster catches it (MuJoCo contact only)
    wheel contact  a sphere r = 0.1 m per wheel (one contact point in the wheel mid-plane, the rolling
                 point of the no-slip model); the cylinder is visual only (two rim contacts would scrub)
    contacts     mu = 1 (rubber on concrete), solref 4 ms, solimp 0.99-0.999: the soft wheel constraints
                 hold to ~1 % (test/test_mujoco_plant.py measures the v-dot residual against (3))
    arm link 1   l_1 = 0.514 m, 2.0 kg (slender rod about its COM: m l^2 / 12)
    arm link 2   l_2 = 0.362 m, 1.2 kg
    viscous friction (D_a): 0.05 N m s/rad on the wheels, 0.10 on the arm joints
    arm drive armature (gear-motor rotor inertia reflected through the gearbox, e.g. 2e-5 kg m^2 x 100^2):
                 0.20 kg m^2 on joint 1, 0.10 on joint 2. Without it the 0.05 kg m^2 distal link is
                 dominated by the paper's 0.8 N m Coulomb term (16 rad/s^2 of friction deceleration).
  The link lengths equal the paper's l_d1 = 0.514 m and l_d2 = 0.362 m, so the virtual point P_R of
  (9)-(10) is the end effector whenever the arm sits at theta_d.
-->
<mujoco model="wmm_2_0">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>
  <option timestep="0.0005" integrator="implicitfast" gravity="0 0 -9.81"/>
  <default>
    <geom contype="1" conaffinity="1" condim="3" friction="1.0 0.005 0.0001" solref="0.004 1" solimp="0.99 0.999 0.001"/>
    <joint armature="0"/>
  </default>
  <custom>
    <text name="wmm_platform" data="2_0"/>
    <text name="wmm_mujoco" data="yes"/>   <!-- a faithful MuJoCo contact model: plant mujoco allowed -->
  </custom>
  <worldbody>
    <light pos="0 0 5" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="50 50 0.1" rgba="0.8 0.8 0.8 1"/>
    <body name="chassis" pos="0 0 0.1">
      <freejoint name="base"/>
      <inertial pos="-0.10 0 0.05" mass="20.0" diaginertia="0.36 0.6375 0.9327"/>
      <geom name="chassis_box" type="box" pos="-0.10 0 0.075" size="0.30 0.22 0.075" contype="0" conaffinity="0" rgba="0.2 0.3 0.8 1"/>
      <geom name="caster" type="sphere" pos="-0.45 0 -0.05" size="0.05" condim="1" priority="1" rgba="0.3 0.3 0.3 1"/>
      <geom name="caster_front" type="sphere" pos="0.18 0 -0.049" size="0.05" condim="1" priority="1" rgba="0.3 0.3 0.3 1"/>
      <body name="wheel_left_link" pos="0 0.25 0">
        <joint name="wheel_left" type="hinge" axis="0 1 0" damping="0.05"/>
        <inertial pos="0 0 0" mass="1.0" diaginertia="0.0026333 0.005 0.0026333"/>
        <geom name="wheel_left_geom" type="sphere" size="0.1" group="3" rgba="0.1 0.1 0.1 0.3"/>
        <geom name="wheel_left_visual" type="cylinder" size="0.1 0.02" quat="0.70710678 0.70710678 0 0" contype="0" conaffinity="0" rgba="0.1 0.1 0.1 1"/>
      </body>
      <body name="wheel_right_link" pos="0 -0.25 0">
        <joint name="wheel_right" type="hinge" axis="0 1 0" damping="0.05"/>
        <inertial pos="0 0 0" mass="1.0" diaginertia="0.0026333 0.005 0.0026333"/>
        <geom name="wheel_right_geom" type="sphere" size="0.1" group="3" rgba="0.1 0.1 0.1 0.3"/>
        <geom name="wheel_right_visual" type="cylinder" size="0.1 0.02" quat="0.70710678 0.70710678 0 0" contype="0" conaffinity="0" rgba="0.1 0.1 0.1 1"/>
      </body>
      <body name="link1" pos="0.20 0 0.175">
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
    <motor name="wheel_right" joint="wheel_right" ctrlrange="-20 20"/>
    <motor name="wheel_left" joint="wheel_left" ctrlrange="-20 20"/>
    <motor name="arm_joint1" joint="arm_joint1" ctrlrange="-20 20"/>
    <motor name="arm_joint2" joint="arm_joint2" ctrlrange="-20 20"/>
  </actuator>
</mujoco>
