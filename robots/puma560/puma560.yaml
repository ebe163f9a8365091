# PUMA 560, standard DH (Paul 1981). Numbers: Corke & Armstrong-Helouvry, ICRA 1994 (consensus set);
# joint limits: Wang & Chen 1991. See README.md beside this file for every number's source.
name: puma560
convention: standard
gravity: [0, 0, -9.81]
base: {xyz: [0, 0, 0], rpy: [0, 0, 0]}
tool: {xyz: [0, 0, 0], rpy: [0, 0, 0]}
links:
  - joint: revolute
    a: 0.0
    alpha: 1.5707963267948966
    d: 0.67183
    theta: 0.0
    limits: [-2.79253, 2.79253]
    # Published: m = 0, I = [0, 0.35, 0]. Made physical for MuJoCo without changing the dynamics:
    # link 1 only turns about y1 (= z0) with its COM on that axis, so m, Ixx, Izz are unobservable.
    mass: 1.0e-3
    com: [0, 0, 0]
    inertia: [0.175, 0.35, 0.175, 0, 0, 0]
    motor: {inertia: 0.0002, gear_ratio: -62.6111, viscous: 0.00148, coulomb: [0.395, -0.435], torque_limit: 97.6}
  - joint: revolute
    a: 0.4318
    alpha: 0.0
    d: 0.0
    theta: 0.0
    limits: [-0.785398, 3.92699]
    mass: 17.4
    com: [-0.3638, 0.006, 0.2275]
    inertia: [0.13, 0.524, 0.539, 0, 0, 0]
    motor: {inertia: 0.0002, gear_ratio: 107.815, viscous: 0.000817, coulomb: [0.126, -0.071], torque_limit: 186.4}
  - joint: revolute
    a: 0.0203
    alpha: -1.5707963267948966
    d: 0.15005
    theta: 0.0
    limits: [-3.92699, 0.785398]
    mass: 4.8
    com: [-0.0203, -0.0141, 0.07]
    inertia: [0.066, 0.086, 0.0125, 0, 0, 0]
    motor: {inertia: 0.0002, gear_ratio: -53.7063, viscous: 0.00138, coulomb: [0.132, -0.105], torque_limit: 89.4}
  - joint: revolute
    a: 0.0
    alpha: 1.5707963267948966
    d: 0.4318
    theta: 0.0
    limits: [-1.91986, 2.96706]
    mass: 0.82
    com: [0, 0.019, 0]
    inertia: [0.0018, 0.0013, 0.0018, 0, 0, 0]
    motor: {inertia: 3.3e-05, gear_ratio: 76.0364, viscous: 7.12e-05, coulomb: [0.0112, -0.0169], torque_limit: 24.2}
  - joint: revolute
    a: 0.0
    alpha: -1.5707963267948966
    d: 0.0
    theta: 0.0
    limits: [-1.74533, 1.74533]
    mass: 0.34
    com: [0, 0, 0]
    inertia: [0.0003, 0.0004, 0.0003, 0, 0, 0]
    motor: {inertia: 3.3e-05, gear_ratio: 71.923, viscous: 8.26e-05, coulomb: [0.00926, -0.0145], torque_limit: 20.1}
  - joint: revolute
    a: 0.0
    alpha: 0.0
    d: 0.0
    theta: 0.0
    limits: [-4.64258, 4.64258]
    mass: 0.09
    com: [0, 0, 0.032]
    inertia: [0.00015, 0.00015, 4.0e-05, 0, 0, 0]
    motor: {inertia: 3.3e-05, gear_ratio: 76.686, viscous: 3.67e-05, coulomb: [0.00396, -0.0105], torque_limit: 21.3}
