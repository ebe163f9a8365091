# The PUMA 560 standing at its start configuration, waiting for commands (README "Commanding the arm"):
# no trajectory of its own, runs until Ctrl-C or `nasrem stop`. A program moves it through the Level-2
# command interface (nasrem.connect(), examples/), `nasrem set` changes its parameters; over the
# network with `--bridge zenoh` (bridge.commands: true to let remote clients command it).
# The same as `nasrem run configs/puma.yaml --idle`.
robot: puma560
clock: realtime
servo: {rate_hz: 1000}
duration_s: 0                   # until Ctrl-C / nasrem stop
plant:
  velocity_noise_std: 0.002     # [rad/s]
  torque_noise_std: 0.02        # [N m]
wm:
  dynamics: {period_s: 0.012}
td:
  servo_algorithm: computed_torque
  C_z: {kind: joint}
  gains: {kp: 400, kv: 40}
  trajectory:
    space: joint
    waypoints:
      - [0.0, -0.5, 0.5, 0.0, 0.8, 0.0]   # the start, held
    segment_s: 1.0
    dwell_s: 0.0
l2:
  torque_fraction: 0.8          # a commanded path may need at most 80 % of each joint's torque limit
  collision_margin_m: 0.005
goals:
  rms_joint_error_rad: 1.0e-3
  max_joint_error_rad: 5.0e-3
  miss_rate: 0.005
