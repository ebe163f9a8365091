# PUMA 560 pressing on a table under hybrid position/force control (td.servo_algorithm: hybrid_force,
# Khatib's unified operational-space form; nasrem.td.executor, nasrem.td.force_task). The tool, 0.1 m
# beyond the flange and 0.5 kg, comes down over the table in position control, approaches along -z
# until the wrist's wrench says contact, presses 20 N along the table's normal, slides 10 cm along x
# while pressing, releases and retracts. The run summary's `force` section measures it against
# MuJoCo's own contact force.
robot:
  description: puma560
  tool: {xyz: [0, 0, 0.1], rpy: [0, 0, 0], mass: 0.5, com: [0, 0, -0.04], inertia: [4.0e-4, 4.0e-4, 1.0e-4, 0, 0, 0]}
servo: {rate_hz: 1000}
plant:
  initial_q: [0, 0.3, -3.0, 0, -0.44, 0]   # IK seed for the first waypoint (elbow up, tool down)
  tool_tip_radius_m: 0.01
  environment:
    # a stiff table: MuJoCo's direct stiffness/damping form of solref (see nasrem.description.environment)
    - name: table
      box: [0.4, 0.4, 0.05]
      pose: {xyz: [0.65, -0.15, 0.225], rpy: [0, 0, 0]}   # its top at z = 0.25 m
      solref: [-10000, -150]
      solimp: [0.9, 0.95, 0.001]
      friction: 0.2
sp:
  wrist: {window: 4}                 # 4 samples of temporal integration: less delay in the force loop
  # every 10th wrist reading while the force task does not read the wrench; every one from its
  # approach to its retract (World Modeling asks SP for them from TD's feedback)
  request: {wrist_rate_divider: 10}
wm:
  dynamics: {period_s: 0.012}
td:
  servo_algorithm: hybrid_force
  C_z:
    kind: world
    T_ee: {xyz: [0, 0, 0.1], rpy: [0, 0, 0]}        # the tool point, the robot's tool
  # position directions stiffer than puma_cartesian's (the table's friction, 4 N, pulls the tool back);
  # along the force direction: integral force control with a little proportional action and damping
  gains: {kp_cartesian: 900, kv_cartesian: 45, k_posture: 0, kf_force: 0.1, ki_force: 700, kv_force: 10}
  trajectory:
    space: cartesian
    # xyz [m] + rpy [rad] of the tool point in the world: down to 5 mm above the table
    waypoints:
      - [0.58, -0.15, 0.35, 3.14159265, 0.0, 0.0]
      - [0.58, -0.15, 0.265, 3.14159265, 0.0, 0.0]
    segment_s: 2.0
    dwell_s: 0.3
  force:
    direction: [0, 0, -1]        # press down on the table
    set_point_n: 20.0
    approach_speed_m_s: 0.0025     # slow enough that the impact does not bounce the tool off the table
    approach_max_travel_m: 0.02
    contact_n: 2.0
    ramp_s: 0.1
    press_s: 0.5
    slide_m: [0.1, 0, 0]
    slide_s: 2.5
    release_s: 0.1
    retract_m: 0.05
    retract_s: 1.0
    limit_n: 60.0
goals:
  rms_cartesian_error_m: 2.0e-3
  max_cartesian_error_m: 0.02
  miss_rate: 0.005
