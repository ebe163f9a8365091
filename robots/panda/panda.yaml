# Franka Emika Panda, modified DH (Craig 1986), 7 DOF redundant. Kinematics: Franka Control Interface
# documentation; inertial parameters: Gaz et al., IEEE RA-L 2019. See README.md beside this file.
name: panda
convention: modified
gravity: [0, 0, -9.81]
base: {xyz: [0, 0, 0], rpy: [0, 0, 0]}
tool: {xyz: [0, 0, 0.103], rpy: [0, 0, -0.7853981633974483]}
links:
  - joint: revolute
    a: 0.0
    alpha: 0.0
    d: 0.333
    theta: 0.0
    limits: [-2.8973, 2.8973]
    velocity_limit: 2.175      # [rad/s] Franka Control Interface: q̇max
    acceleration_limit: 15  # [rad/s²] q̈max
    mass: 4.970684
    com: [0.003875, 0.002081, 0]
    inertia: [0.70337, 0.70661, 0.009117, -0.000139, 0.019169, 0.006772]
    motor: {torque_limit: 87.0}
  - joint: revolute
    a: 0.0
    alpha: -1.5707963267948966
    d: 0.0
    theta: 0.0
    limits: [-1.7628, 1.7628]
    velocity_limit: 2.175      # [rad/s] Franka Control Interface: q̇max
    acceleration_limit: 7.5  # [rad/s²] q̈max
    mass: 0.646926
    com: [-0.003141, -0.02872, 0.003495]
    inertia: [0.007962, 0.02811, 0.025995, -0.003925, 0.000704, 0.010254]
    motor: {torque_limit: 87.0}
  - joint: revolute
    a: 0.0
    alpha: 1.5707963267948966
    d: 0.316
    theta: 0.0
    limits: [-2.8973, 2.8973]
    velocity_limit: 2.175      # [rad/s] Franka Control Interface: q̇max
    acceleration_limit: 10  # [rad/s²] q̈max
    mass: 3.228604
    com: [0.027518, 0.039252, -0.066502]
    inertia: [0.037242, 0.036155, 0.01083, -0.004761, -0.012805, -0.011396]
    motor: {torque_limit: 87.0}
  - joint: revolute
    a: 0.0825
    alpha: 1.5707963267948966
    d: 0.0
    theta: 0.0
    limits: [-3.0718, -0.0698]
    velocity_limit: 2.175      # [rad/s] Franka Control Interface: q̇max
    acceleration_limit: 12.5  # [rad/s²] q̈max
    mass: 3.587895
    com: [-0.05317, 0.104419, 0.027454]
    inertia: [0.025853, 0.019552, 0.028323, 0.007796, 0.008641, -0.001332]
    motor: {torque_limit: 87.0}
  - joint: revolute
    a: -0.0825
    alpha: -1.5707963267948966
    d: 0.384
    theta: 0.0
    limits: [-2.8973, 2.8973]
    velocity_limit: 2.61      # [rad/s] Franka Control Interface: q̇max
    acceleration_limit: 15  # [rad/s²] q̈max
    mass: 1.225946
    com: [-0.011953, 0.041065, -0.038437]
    inertia: [0.035549, 0.029474, 0.008627, -0.002117, 0.000229, -0.004037]
    motor: {torque_limit: 12.0}
  - joint: revolute
    a: 0.0
    alpha: 1.5707963267948966
    d: 0.0
    theta: 0.0
    limits: [-0.0175, 3.7525]
    velocity_limit: 2.61      # [rad/s] Franka Control Interface: q̇max
    acceleration_limit: 20  # [rad/s²] q̈max
    mass: 1.666555
    com: [0.060149, -0.014117, -0.010517]
    inertia: [0.001964, 0.004354, 0.005433, 0.000109, 0.000341, -0.001158]
    motor: {torque_limit: 12.0}
  - joint: revolute
    a: 0.088
    alpha: 1.5707963267948966
    d: 0.107
    theta: 0.0
    limits: [-2.8973, 2.8973]
    velocity_limit: 2.61      # [rad/s] Franka Control Interface: q̇max
    acceleration_limit: 20  # [rad/s²] q̈max
    mass: 0.735522
    # In frame 7, the flange frame (d: 0.107 above): Gaz et al. print z 0.061597 in the FCI frame 7, 0.107 m back along z7.
    com: [0.010517, -0.004252, -0.045403]
    inertia: [0.012516, 0.010027, 0.004815, -0.000428, -0.000741, -0.001196]
    motor: {torque_limit: 12.0}
