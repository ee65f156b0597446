# wmm demo: the scenario paper_fig5_9 as run (from config/paper_fig5_9.yaml)
wmm_controller:
  ros__parameters:
    controller: neural_ppf
    rate_hz: 1000.0
    model:
      description: wmm_2_0.xml
      nominal_scale: 0.8
      theta_d: [0.7853981633974483, 0.7853981633974483]
    nominal_compensation: false
    gains:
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
      hidden: 6
      inputs: [cos_phi, sin_phi, q_r, v, e, ppf_clock]
      gamma_w: 2.0
      gamma_v: 2.0
      delta_w: 0.005
      delta_v: 0.005
      kn: 1.0
      seed: 0
      v0_scale: 0.5
      projection: false
      w_max: 10.0
      v_max: 10.0
    arc:
      enabled: true
      gamma_alpha: [0.25, 2.5e-07]
      delta_alpha: 0.25
      gamma_t: 200.0
      alpha0: [0.0, 0.0]
      projection: false
      alpha_max: 100.0
    limits: {torque: 20.0, saturation: clip, anti_windup: false}
    baseline:
      lambda0: [10.0, 10.0, 0.5, 0.5]
      lambda1: [0.1, 0.1, 0.05, 0.05]
      k: [50.0, 50.0, 2.5, 2.5]
      gamma_t: 1000.0
      gamma_theta: [0.025, 0.005, 5.0e-05, 0.0005]
      sigma_scale: 0.5
    state_timeout: 0.1
    mode: lockstep
wmm_sim:
  ros__parameters:
    mode: lockstep
    plant: ideal
    dt: 0.001
    physics_dt: 0.0005
    duration: 2.0
    model: {description: wmm_2_0.xml}
    q0: [2.0, 0.0, 0.0, -0.7853981633974483, -0.7853981633974483]
    limits: {torque: 20.0}
    command_timeout: 0.05
    disturbance: {enabled: true, amplitude: 0.25, frequency: 0.05, coulomb: 0.8}
    payload: {mass: 0.0}
    publish_rate_hz: 0.0
    wait_for_subscribers: [wmm_recorder]
wmm_reference:
  ros__parameters:
    shape: circle
    center: [0.0, 0.0]
    radius: 2.0
    omega: 0.2
    phase0: 0.0
    arm_targets: [0.7853981633974483, 0.7853981633974483]
    preview_s: 0.5
    preview_dt: 0.01
    model: {description: wmm_2_0.xml}
wmm_recorder:
  ros__parameters: {output: bags/sample_paper_fig5_9_2s/bag, scenario: paper_fig5_9,
    scenario_file: bags/sample_paper_fig5_9_2s/params.yaml}
