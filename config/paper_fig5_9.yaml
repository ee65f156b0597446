# Section 4, first simulation (Figs 5-9), exactly as the paper sets it.
# The paper leaves out the circle and the robot's numbers (its ref. [40]): our choices are in the README
# (circle r = 2 m about the origin at 0.2 rad/s, q(0) = [2, 0, 0, -pi/4, -pi/4], robot wmm_2_0.xml).
# Doubles are written with a decimal point: ROS 2 types 50 as an integer and refuses it for a double.
/**/wmm_sim:
  ros__parameters:
    mode: lockstep
    plant: ideal
    dt: 0.001
    physics_dt: 0.0005
    duration: 60.0
    model:
      description: wmm_2_0.xml
    q0: [2.0, 0.0, 0.0, -0.7853981633974483, -0.7853981633974483]
    limits:
      torque: 20.0
    disturbance:          # tau_d = 0.25 sin(0.05 t) [1,1,1,1] + 0.8 sgn(v)
      enabled: true
      amplitude: 0.25
      frequency: 0.05
      coulomb: 0.8
    payload:
      mass: 0.0
/**/wmm_reference:
  ros__parameters:
    shape: circle
    center: [0.0, 0.0]
    radius: 2.0
    omega: 0.2
    phase0: 0.0
    arm_targets: [0.7853981633974483, 0.7853981633974483]   # theta_d1 = theta_d2 = pi/4
    preview_s: 5.0
    preview_dt: 0.01
/**/wmm_controller:
  ros__parameters:
    controller: neural_ppf
    rate_hz: 1000.0
    model:
      description: wmm_2_0.xml
      nominal_scale: 0.8          # the designer's guess D-hat (26): 20 % light on every inertia
      theta_d: [0.7853981633974483, 0.7853981633974483]
    nominal_compensation: false   # exactly the paper
    gains:                        # K_P = K_D = 50 I, K_I = 4 I; beta1 = 1, beta2 = 0.08 (48)
      kp: [50.0, 50.0, 50.0, 50.0]
      ki: [4.0, 4.0, 4.0, 4.0]
      kd: [50.0, 50.0, 50.0, 50.0]
      beta1: [1.0, 1.0, 1.0, 1.0]
      beta2: [0.08, 0.08, 0.08, 0.08]
    ppf:
      a: [4.0, 4.0, 2.5, 2.5]
      b: [4.0, 4.0, 2.5, 2.5]
      p: [2.0, 2.0, 2.0, 2.0]
      mu0: [1.0, 1.0, 1.0, 1.0]
      mu_inf: [0.05, 0.05, 0.05, 0.05]
      lambda: [0.2, 0.2, 0.2, 0.2]
    nn:
      enabled: true
      hidden: 6                   # N_h = 6, N_i = 15 (README: x_w), N_o = 4
      inputs: [cos_phi, sin_phi, q_r, v, e, ppf_clock]
      gamma_w: 2.0
      gamma_v: 2.0
      delta_w: 0.005
      delta_v: 0.005
      kn: 1.0
      seed: 0
      v0_scale: 0.5
      projection: false           # "the projection is not applied to this simulation"
    arc:
      enabled: true
      gamma_alpha: [0.25, 0.00000025]   # 0.25 diag[1, 1e-6]
      delta_alpha: 0.25
      gamma_t: 200.0
      alpha0: [0.0, 0.0]
      projection: false
    limits:
      torque: 20.0
