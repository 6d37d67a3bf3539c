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
    # Joint speed and acceleration limits [hinge, tilt]: quasi-static, slow against gravity
    # (each within [0.001, 10] rad/s and [0.001, 100] rad/s^2).
    max_velocity: [0.5, 0.5]
    max_acceleration: [2.0, 2.0]
    # Hold after each fall while the part settles, s.
    settle_time: 0.8
    # Wanted tilt clearance of stable moves from shadow boundaries, rad.
    clearance: 0.05
    # Overshoot past a boundary, rad: at least min_overshoot; with a friction bound
    # mu_max, sized (up to max_overshoot) so that friction cannot hold the part, with
    # a settle pause min_overshoot past the boundary (where a slippery part falls).
    min_overshoot: 0.03
    max_overshoot: 0.8
    # Flat start: tilt past flat, rad; the palms then hold while the part slides down
    # to the hinge (as long as a frictionless slide of the whole palm takes).
    flat_start_tilt: 0.006
    # With mu_max > 0, the flat start then ramps the tilt on at this rate, rad/s,
    # to flat_start_tilt past the friction angle (friction holds a part on a palm
    # tilted less), so that a part with any friction up to mu_max slides down slowly.
    flat_start_ramp_rate: 0.02
    # Simulated trials that check each plan on the pymunk rig at friction mu_max
    # before it is returned (0: off, for speed; a trial takes about 0.3 s).
    simulation_trials: 0
    # With mu_max > 0: refuse rather than return a plan whose crossings are not
    # all friction-verified (such a plan otherwise carries a warning).
    require_friction_verified: false
    default_objective: most_robust
    default_mu_max: 0.0
    joint_names: [hinge, tilt]
    execution_timeout: 60.0
    # Executing: wait this long for joint states (and the driver's trajectory subscription), s.
    driver_timeout: 2.0
    graph_cache_size: 16
    estimate_rate: 10.0
    # Topics of the driver (read-only parameters); relative names are in the node's
    # namespace, where the driver's are (run both with the same __ns).
    driver_trajectory_topic: cone_driver/joint_trajectory
    driver_object_state_topic: cone_driver/object_state
    joint_states_topic: joint_states
cone_driver:
  ros__parameters:
    # sim (the pymunk rig) or ros2_control (a joint_trajectory_controller).
    backend: sim
    joint_names: [hinge, tilt]
    # Setpoint streaming rate, Hz; rate of joint_states and ~/object_state; of ~/markers (0: none).
    # sim: a whole number of 600 Hz physics steps a control period and of periods between
    # publications, the nearest (warned at start when a rate comes out otherwise).
    control_rate: 100.0
    publish_rate: 50.0
    marker_rate: 10.0
    # Joint limits: keep them equal to cone_planner's above.
    phi_min: 0.5
    phi_max: 2.6
    beta_min: -1.4
    beta_max: 1.4
    max_velocity: [0.5, 0.5]
    palm_length: 0.25
    # sim backend: the part and friction at start-up (~/reset changes them).
    parts_library: ""
    part: example
    friction: 0.19
    # With use_sim_time: sim seconds per wall second; 0: as fast as possible.
    real_time_factor: 1.0
    # Initial placement: "state" (initial_edge_index flush on initial_palm at
    # initial_phi, initial_beta) or "flat" (lying on the horizontal palm at
    # initial_flat_position, m; initial_beta is then ignored).
    initial_placement: state
    initial_palm: left
    initial_edge_index: 0
    initial_phi: 1.5707963267948966
    initial_beta: 0.0
    initial_flat_position: 0.1
    # ros2_control backend: trajectories go to <controller_name>/joint_trajectory;
    # joint states are relayed from the broadcaster's topic to joint_states
    # (run the broadcaster with use_local_topics: true, or remap it here).
    controller_name: joint_trajectory_controller
    controller_joint_states_topic: joint_state_broadcaster/joint_states
