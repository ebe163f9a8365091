# The PUMA 560 holding its tool 10 cm above a table under hybrid position/force control, waiting for
# Level-2 commands (README "Commanding the arm"): tool poses along straight lines (move_pose) and force
# segments (force_segment: approach, press, slide, release, retract from where the plan ends, with
# td.force's values below and the segment's own). No plan or force task of its own; runs until Ctrl-C
# or `nasrem stop`. examples/press_and_slide.py commands it.
robot:
  description: puma560
  tool: {xyz: [0, 0, 0.1], rpy: [0, 0, 0], mass: 0.5, com: [0, 0, -0.04], inertia: [4.0e-4, 4.0e-4, 1.0e-4, 0, 0, 0]}
clock: realtime
servo: {rate_hz: 1000}
duration_s: 0                   # until Ctrl-C / nasrem stop
plant:
  initial_q: [0, 0.3, -3.0, 0, -0.44, 0]   # IK seed for the start pose (elbow up, tool down)
  tool_tip_radius_m: 0.01
  environment:
    # the table of puma_force.yaml: its top at z = 0.25 m
    - name: table
      box: [0.4, 0.4, 0.05]
      pose: {xyz: [0.65, -0.15, 0.225], rpy: [0, 0, 0]}
      solref: [-10000, -150]
      solimp: [0.9, 0.95, 0.001]
      friction: 0.2
sp:
  wrist: {window: 4}
  # every 10th wrist reading while the force task does not read the wrench; every one from its
  # approach to its retract (World Modeling asks SP for them from TD's feedback)
  request: {wrist_rate_divider: 10}
wm:
  dynamics: {period_s: 0.012}
td:
  servo_algorithm: hybrid_force
  C_z:
    kind: world
    T_ee: {xyz: [0, 0, 0.1], rpy: [0, 0, 0]}
  gains: {kp_cartesian: 900, kv_cartesian: 45, k_posture: 0, kf_force: 0.1, ki_force: 700, kv_force: 10}
  trajectory:
    space: cartesian
    waypoints:
      - [0.58, -0.15, 0.35, 3.14159265, 0.0, 0.0]   # the start, held: 10 cm above the table
    segment_s: 1.0
    dwell_s: 0.0
  force:
    after_plan: false            # force segments come from Level 2 only
    direction: [0, 0, -1]        # their defaults: press down on the table at 20 N,
    set_point_n: 20.0
    approach_speed_m_s: 0.005    # from 6 cm above the table (a pose line keeps the tool's hull 5 mm off)
    approach_max_travel_m: 0.06
    slide_m: [0.05, 0, 0]        # slide 5 cm along x, retract 5 cm
    slide_s: 1.5
    retract_m: 0.05
    retract_s: 1.0
    limit_n: 60.0                # the safety limits a segment cannot change
l2:
  torque_fraction: 0.8
  collision_margin_m: 0.005
goals:
  rms_cartesian_error_m: 2.0e-3
  max_cartesian_error_m: 0.02
  miss_rate: 0.005
