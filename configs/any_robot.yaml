# Any serial arm under joint-space computed torque (NIST TN 1258 §4.3), on a joint trajectory made from
# the robot's own limits: each joint out and back by a quarter of its range around the start, at 0.4 of
# its speed and acceleration limits (td.trajectory.generate: sweep). The robot's self-test runs before
# the first torque (nasrem robot check). Measured in lockstep: joint RMS 0.5 mrad (UR5 of example-robot-data),
# 1.8 mrad (its Panda; 2.3 at half the limits), within the 2 mrad goal. Run it on your arm:
#   nasrem run configs/any_robot.yaml --set robot=PATH.urdf          (or .xml: MJCF; or a robot YAML)
#   nasrem run configs/any_robot.yaml --set robot.file=PATH --set robot.tip_link=LINK   (a branching file)
robot: panda
servo: {rate_hz: 1000}
wm:
  dynamics: {period_s: 0.012}
td:
  servo_algorithm: computed_torque   # the gains are accelerations per error: any arm's inertia is in A
  C_z: {kind: joint}
  gains:
    kp: 400                          # [1/s²] critically damped at 20 rad/s
    kv: 40                           # [1/s]
    pd_omega: 30                     # [rad/s] pd, pd_gravity, feedforward: gains from the arm's inertia (default)
  trajectory:
    space: joint
    generate: sweep
    sweep_fraction: 0.25
    speed_fraction: 0.4
    dwell_s: 0.5
goals:
  rms_joint_error_rad: 2.0e-3
  max_joint_error_rad: 1.0e-2
  miss_rate: 0.005
