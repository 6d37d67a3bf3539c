# Parameters of the cone_manipulator nodes (ROS 2 params-file format).
# SI units: radians, metres, seconds. The planner's core reads the
# cone_planner section too (cone-manipulator plan), so one file sets both.
cone_planner:
  ros__parameters:
    # Parts library (YAML); empty: the package's config/parts.yaml.
    parts_library: ""
    # Device limits. The paper's physical plans kept the cone open: phi >= 0.5.
    phi_min: 0.5
    phi_max: 2.6
    beta_min: -1.4
    beta_max: 1.4
    palm_length: 0.25
    # Forbid falls in which the part slides over the hinge from one palm to the other.
    forbid_hinge_crossing: true
    # Joint speed and acceleration limits [hinge, tilt]: quasi-static, slow against gravity.
    max_velocity: [0.5, 0.5]
    max_acceleration: [2.0, 2.0]
    # Hold after each fall while the part settles, s.
    settle_time: 0.8
    # Wanted tilt clearance of stable moves from shadow boundaries, rad.
    clearance: 0.05
    # Overshoot past a boundary, rad (plus atan(mu_max) with a friction bound).
    min_overshoot: 0.03
    max_overshoot: 0.4
    default_objective: most_robust
    default_mu_max: 0.0
    joint_names: [hinge, tilt]
    execution_timeout: 60.0
    graph_cache_size: 16
    estimate_rate: 10.0
cone_driver:
  ros__parameters:
    backend: sim
    joint_names: [hinge, tilt]
    control_rate: 100.0
    # sim backend
    part: example
    friction: 0.19
    palm_length: 0.25
    real_time_factor: 1.0
    # ros2_control backend
    controller_name: joint_trajectory_controller
    publish_rate: 50.0
