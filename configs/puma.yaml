# The demo: a PUMA 560 under joint-space computed-torque control (NIST TN 1258 §4.3) through a ~10 s
# trajectory with joint speeds up to ~1.7 rad/s. The world model refreshes the dynamics every 12 ms
# (§4.2); the kinematics runs at the 1 kHz servo rate.
robot: puma560
clock: realtime
servo: {rate_hz: 1000}
plant:
  velocity_noise_std: 0.002     # [rad/s]
  torque_noise_std: 0.02        # [N m]
wm:
  dynamics: {period_s: 0.012}
td:
  servo_algorithm: computed_torque
  C_z: {kind: joint}
  gains: {kp: 400, kv: 40}      # [1/s²], [1/s]: critically damped at 20 rad/s
  trajectory:
    space: joint
    waypoints:
      - [0.0, -0.5, 0.5, 0.0, 0.8, 0.0]
      - [1.2, 0.3, -0.6, 1.0, -0.5, 1.2]
      - [-0.8, 0.6, -1.2, -0.8, 0.9, -1.0]
      - [0.4, -0.2, 0.2, 0.5, -0.6, 0.8]
      - [0.0, -0.5, 0.5, 0.0, 0.8, 0.0]
    segment_s: 2.25
    dwell_s: 0.5
