# Two live goals for config/default.yaml (circle r = 2 m about the origin, ω = 0.2 rad/s, arm at π/4, π/4):
# sent mid-run on /wmm_controller/joint_trajectory (or `wmm run --goals`), as a joint_trajectory_controller
# takes them (docs/trajectories.md, "Live goals"). Times in seconds; stamp = when the goal starts (0 = now).
goals:
  - send_at: 1.0          # sim time it is sent
    stamp: 2.0            # the switch: from the reference in force at t = 2 s …
    joint_names: [x_R, y_R, arm_joint1, arm_joint2]
    points:               # … through these points (no velocities: a C² spline, at rest at the end)
      - {time_from_start: 1.5, positions: [1.6, 1.2, 0.9, 0.6]}
      - {time_from_start: 3.0, positions: [1.2, 1.6, 0.7, 0.9]}
  - send_at: 4.0
    stamp: 5.5            # replaces the first goal's held end point at 5.5 s
    joint_names: [arm_joint2, arm_joint1, y_R, x_R]   # (any order)
    points:
      - {time_from_start: 1.0, positions: [0.8, 0.8, 1.9, 0.9], velocities: [0, 0, 0.1, -0.1],
         accelerations: [0, 0, 0, 0]}
      - {time_from_start: 2.5, positions: [0.78, 0.78, 2.0, 0.7], velocities: [0, 0, 0, 0],
         accelerations: [0, 0, 0, 0]}
