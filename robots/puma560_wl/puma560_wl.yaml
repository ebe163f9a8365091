# PUMA 560 in Whitney-Lozinski form (NIST TN 1258 §5.1), made from robots/puma560 by
# scripts/whitney_lozinski_puma.py: link frames F_i = D_i Rx(pi/2) of the standard DH frames D_i.
# tests/test_whitney_lozinski.py holds it equal to the DH PUMA. See README.md beside this file.
name: puma560_wl
convention: whitney_lozinski
gravity: [0.0, 0.0, -9.81]
base: {xyz: [0.0, 0.0, 0.0], rpy: [1.570796326794897, 0.0, 0.0]}
tool: {xyz: [0.0, 0.0, 0.0], rpy: [-1.570796326794897, 0.0, 0.0]}
links:
  - joint: revolute
    theta: 0.0
    y: 0.67183
    z: 0.0
    phi: 0.0
    omega: 0.0
    psi: 1.570796326794897
    limits: [-2.79253, 2.79253]
    mass: 0.001
    com: [0.0, 0.0, 0.0]
    inertia: [0.175, 0.175, 0.35, 0.0, 0.0, 0.0]
    motor: {inertia: 0.0002, gear_ratio: -62.6111, viscous: 0.00148, coulomb: [0.395, -0.435], torque_limit: 97.6}
  - joint: revolute
    theta: 1.570796326794897
    y: 0.0
    z: 0.4318
    phi: 0.0
    omega: -1.570796326794897
    psi: 0.0
    limits: [-0.785398, 3.92699]
    mass: 17.4
    com: [-0.3638, 0.2275, -0.006]
    inertia: [0.13, 0.539, 0.524, 0.0, 0.0, 0.0]
    motor: {inertia: 0.0002, gear_ratio: 107.815, viscous: 0.000817, coulomb: [0.126, -0.071], torque_limit: 186.4}
  - joint: revolute
    theta: 1.570796326794896
    y: 0.15005
    z: 0.0203
    phi: 0.0
    omega: -1.570796326794896
    psi: -1.570796326794897
    limits: [-3.92699, 0.785398]
    mass: 4.8
    com: [-0.0203, 0.07, 0.0141]
    inertia: [0.066, 0.0125, 0.086, 0.0, 0.0, 0.0]
    motor: {inertia: 0.0002, gear_ratio: -53.7063, viscous: 0.00138, coulomb: [0.132, -0.105], torque_limit: 89.4}
  - joint: revolute
    theta: 0.0
    y: 0.4318
    z: 0.0
    phi: 0.0
    omega: 0.0
    psi: 1.570796326794897
    limits: [-1.91986, 2.96706]
    mass: 0.82
    com: [0.0, 0.0, -0.019]
    inertia: [0.0018, 0.0018, 0.0013, 0.0, 0.0, 0.0]
    motor: {inertia: 3.3e-05, gear_ratio: 76.0364, viscous: 7.12e-05, coulomb: [0.0112, -0.0169], torque_limit: 24.2}
  - joint: revolute
    theta: 0.0
    y: 0.0
    z: 0.0
    phi: 0.0
    omega: 0.0
    psi: -1.570796326794897
    limits: [-1.74533, 1.74533]
    mass: 0.34
    com: [0.0, 0.0, 0.0]
    inertia: [0.0003, 0.0003, 0.0004, 0.0, 0.0, 0.0]
    motor: {inertia: 3.3e-05, gear_ratio: 71.923, viscous: 8.26e-05, coulomb: [0.00926, -0.0145], torque_limit: 20.1}
  - joint: revolute
    theta: 0.0
    y: 0.0
    z: 0.0
    phi: 0.0
    omega: 0.0
    psi: 0.0
    limits: [-4.64258, 4.64258]
    mass: 0.09
    com: [0.0, 0.032, 0.0]
    inertia: [0.00015, 4e-05, 0.00015, 0.0, 0.0, 0.0]
    motor: {inertia: 3.3e-05, gear_ratio: 76.686, viscous: 3.67e-05, coulomb: [0.00396, -0.0105], torque_limit: 21.3}
