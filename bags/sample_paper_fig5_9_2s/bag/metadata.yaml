rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    wmm.lost: '{}'
    wmm.params: "wmm_controller:\n  ros__parameters:\n    actuators: []\n    arc:\n\
      \      alpha0:\n      - 0.0\n      - 0.0\n      alpha_max: 100.0\n      delta_alpha:
      0.25\n      enabled: true\n      gamma_alpha:\n      - 0.25\n      - 2.5e-07\n\
      \      gamma_t: 200.0\n      projection: false\n    baseline:\n      gamma_t:
      1000.0\n      gamma_theta:\n      - 0.025\n      - 0.005\n      - 5.0e-05\n\
      \      - 0.0005\n      k:\n      - 50.0\n      - 50.0\n      - 2.5\n      -
      2.5\n      lambda0:\n      - 10.0\n      - 10.0\n      - 0.5\n      - 0.5\n\
      \      lambda1:\n      - 0.1\n      - 0.1\n      - 0.05\n      - 0.05\n    \
      \  sigma_scale: 0.5\n    controller: neural_ppf\n    gains:\n      beta1:\n\
      \      - 1.0\n      - 1.0\n      - 1.0\n      - 1.0\n      beta2:\n      - 0.08\n\
      \      - 0.08\n      - 0.08\n      - 0.08\n      kd:\n      - 50.0\n      -
      50.0\n      - 50.0\n      - 50.0\n      ki:\n      - 4.0\n      - 4.0\n    \
      \  - 4.0\n      - 4.0\n      kp:\n      - 50.0\n      - 50.0\n      - 50.0\n\
      \      - 50.0\n    limits:\n      anti_windup: false\n      saturation: clip\n\
      \      torque: 20.0\n    mode: lockstep\n    model:\n      description: wmm_2_0.xml\n\
      \      nominal_scale: 0.8\n      theta_d:\n      - 0.7853981633974483\n    \
      \  - 0.7853981633974483\n    nn:\n      delta_v: 0.005\n      delta_w: 0.005\n\
      \      enabled: true\n      gamma_v: 2.0\n      gamma_w: 2.0\n      hidden:
      6\n      inputs:\n      - cos_phi\n      - sin_phi\n      - q_r\n      - v\n\
      \      - e\n      - ppf_clock\n      kn: 1.0\n      projection: false\n    \
      \  seed: 0\n      v0_scale: 0.5\n      v_max: 10.0\n      w_max: 10.0\n    nominal_compensation:
      false\n    outputs: []\n    ppf:\n      a:\n      - 4.0\n      - 4.0\n     \
      \ - 2.5\n      - 2.5\n      b:\n      - 4.0\n      - 4.0\n      - 2.5\n    \
      \  - 2.5\n      lambda:\n      - 0.2\n      - 0.2\n      - 0.2\n      - 0.2\n\
      \      mu0:\n      - 1.0\n      - 1.0\n      - 1.0\n      - 1.0\n      mu_inf:\n\
      \      - 0.05\n      - 0.05\n      - 0.05\n      - 0.05\n      p:\n      - 2.0\n\
      \      - 2.0\n      - 2.0\n      - 2.0\n    rate_hz: 1000.0\n    start_type_description_service:
      true\n    state_timeout: 0.1\n    use_sim_time: true\nwmm_reference:\n  ros__parameters:\n\
      \    arm_targets:\n    - 0.7853981633974483\n    - 0.7853981633974483\n    center:\n\
      \    - 0.0\n    - 0.0\n    extra_targets: []\n    model:\n      description:
      wmm_2_0.xml\n    omega: 0.2\n    phase0: 0.0\n    preview_dt: 0.01\n    preview_s:
      0.5\n    radius: 2.0\n    shape: circle\n    start_type_description_service:
      true\n    use_sim_time: true\nwmm_sim:\n  ros__parameters:\n    actuators: []\n\
      \    command_timeout: 0.05\n    disturbance:\n      amplitude: 0.25\n      coulomb:
      0.8\n      enabled: true\n      frequency: 0.05\n    dt: 0.001\n    duration:
      2.0\n    limits:\n      torque: 20.0\n    mode: lockstep\n    model:\n     \
      \ description: wmm_2_0.xml\n    payload:\n      mass: 0.0\n    physics_dt: 0.0005\n\
      \    plant: ideal\n    publish_rate_hz: 0.0\n    q0:\n    - 2.0\n    - 0.0\n\
      \    - 0.0\n    - -0.7853981633974483\n    - -0.7853981633974483\n    start_type_description_service:
      true\n    use_sim_time: false\n    wait_for_subscribers:\n    - wmm_recorder\n"
    wmm.recorded_at: '2026-12-12T16:16:57+00:00'
    wmm.recorder: "compression: zstd\ndrain_s: 0.3\nexclude: ''\nmin_free_mb: 50.0\n\
      output: bags/sample_paper_fig5_9_2s/bag\noutput_dir: bags\nparam_nodes:\n- wmm_sim\n\
      - wmm_reference\n- wmm_controller\nqueue_depth: 10000\nready_timeout: 30.0\n\
      regex: ''\nscenario: paper_fig5_9\nscenario_file: bags/sample_paper_fig5_9_2s/params.yaml\n\
      stamp_tolerance_s: 5.0\nstop_on_sim_exit: true\nstorage: mcap\ntopics: []\n"
    wmm.scenario: paper_fig5_9
    wmm.scenario_file: "# wmm demo: the scenario paper_fig5_9 as run (from config/paper_fig5_9.yaml)\n\
      wmm_controller:\n  ros__parameters:\n    controller: neural_ppf\n    rate_hz:
      1000.0\n    model:\n      description: wmm_2_0.xml\n      nominal_scale: 0.8\n\
      \      theta_d: [0.7853981633974483, 0.7853981633974483]\n    nominal_compensation:
      false\n    gains:\n      kp: [50.0, 50.0, 50.0, 50.0]\n      ki: [4.0, 4.0,
      4.0, 4.0]\n      kd: [50.0, 50.0, 50.0, 50.0]\n      beta1: [1.0, 1.0, 1.0,
      1.0]\n      beta2: [0.08, 0.08, 0.08, 0.08]\n    ppf:\n      a: [4.0, 4.0, 2.5,
      2.5]\n      b: [4.0, 4.0, 2.5, 2.5]\n      p: [2.0, 2.0, 2.0, 2.0]\n      mu0:
      [1.0, 1.0, 1.0, 1.0]\n      mu_inf: [0.05, 0.05, 0.05, 0.05]\n      lambda:
      [0.2, 0.2, 0.2, 0.2]\n    nn:\n      enabled: true\n      hidden: 6\n      inputs:
      [cos_phi, sin_phi, q_r, v, e, ppf_clock]\n      gamma_w: 2.0\n      gamma_v:
      2.0\n      delta_w: 0.005\n      delta_v: 0.005\n      kn: 1.0\n      seed:
      0\n      v0_scale: 0.5\n      projection: false\n      w_max: 10.0\n      v_max:
      10.0\n    arc:\n      enabled: true\n      gamma_alpha: [0.25, 2.5e-07]\n  \
      \    delta_alpha: 0.25\n      gamma_t: 200.0\n      alpha0: [0.0, 0.0]\n   \
      \   projection: false\n      alpha_max: 100.0\n    limits: {torque: 20.0, saturation:
      clip, anti_windup: false}\n    baseline:\n      lambda0: [10.0, 10.0, 0.5, 0.5]\n\
      \      lambda1: [0.1, 0.1, 0.05, 0.05]\n      k: [50.0, 50.0, 2.5, 2.5]\n  \
      \    gamma_t: 1000.0\n      gamma_theta: [0.025, 0.005, 5.0e-05, 0.0005]\n \
      \     sigma_scale: 0.5\n    state_timeout: 0.1\n    mode: lockstep\nwmm_sim:\n\
      \  ros__parameters:\n    mode: lockstep\n    plant: ideal\n    dt: 0.001\n \
      \   physics_dt: 0.0005\n    duration: 2.0\n    model: {description: wmm_2_0.xml}\n\
      \    q0: [2.0, 0.0, 0.0, -0.7853981633974483, -0.7853981633974483]\n    limits:
      {torque: 20.0}\n    command_timeout: 0.05\n    disturbance: {enabled: true,
      amplitude: 0.25, frequency: 0.05, coulomb: 0.8}\n    payload: {mass: 0.0}\n\
      \    publish_rate_hz: 0.0\n    wait_for_subscribers: [wmm_recorder]\nwmm_reference:\n\
      \  ros__parameters:\n    shape: circle\n    center: [0.0, 0.0]\n    radius:
      2.0\n    omega: 0.2\n    phase0: 0.0\n    arm_targets: [0.7853981633974483,
      0.7853981633974483]\n    preview_s: 0.5\n    preview_dt: 0.01\n    model: {description:
      wmm_2_0.xml}\nwmm_recorder:\n  ros__parameters: {output: bags/sample_paper_fig5_9_2s/bag,
      scenario: paper_fig5_9,\n    scenario_file: bags/sample_paper_fig5_9_2s/params.yaml}\n"
    wmm.sim_time_s: '[0.0, 1.999]'
    wmm.wall_s: '5.646289763'
  duration:
    nanoseconds: 1999000000
  files:
  - duration:
      nanoseconds: 1999000000
    message_count: 10085
    path: bag.mcap
    starting_time:
      nanoseconds_since_epoch: 0
  message_count: 10085
  relative_file_paths:
  - bag.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 0
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 9
    topic_metadata:
      name: /rosout
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: transient_local
        history: unknown
        lifespan:
          nsec: 0
          sec: 10
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: transient_local
        history: unknown
        lifespan:
          nsec: 0
          sec: 10
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: rcl_interfaces/msg/Log
      type_description_hash: 
        RIHS01_e28ce254ca8abc06abf92773b74602cdbf116ed34fbaf294fb9f81da9f318eac
  - message_count: 54
    topic_metadata:
      name: /parameter_events
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: rcl_interfaces/msg/ParameterEvent
      type_description_hash: 
        RIHS01_043e627780fcad87a22d225bc2a037361dba713fca6a6b9f4b869a5aa0393204
  - message_count: 8
    topic_metadata:
      name: /reference
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: transient_local
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: trajectory_msgs/msg/JointTrajectory
      type_description_hash: 
        RIHS01_179b33eba59d676f6d967ac71fe35e7ca2f64b2f3928f4a018cec115e213796e
  - message_count: 14
    topic_metadata:
      name: /diagnostics
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: diagnostic_msgs/msg/DiagnosticArray
      type_description_hash: 
        RIHS01_5a8a36efb05fb25070fa0fb3810290c0e6cd4862b54a8fb975a1ee8dc55a333e
  - message_count: 2000
    topic_metadata:
      name: /joint_states
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: 
        RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  - message_count: 2000
    topic_metadata:
      name: /odom
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
      type_description_hash: 
        RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0
  - message_count: 2000
    topic_metadata:
      name: /clock
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: rosgraph_msgs/msg/Clock
      type_description_hash: 
        RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564
  - message_count: 2000
    topic_metadata:
      name: /wmm_controller/commands
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: std_msgs/msg/Float64MultiArray
      type_description_hash: 
        RIHS01_1025ddc6b9552d191f89ef1a8d2f60f3d373e28b283d8891ddcc974e8c55397f
  - message_count: 2000
    topic_metadata:
      name: /wmm_controller/internals
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: 
        RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  version: 9
