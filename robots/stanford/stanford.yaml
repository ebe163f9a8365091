# Stanford arm, standard DH, joint 3 prismatic (d is the joint variable). Paul 1981 / Corke's Robotics
# Toolbox data set. Kinematics only: the published masses and centres of mass are not physically
# consistent, so no inertial data is shipped (see README.md beside this file).
name: stanford
convention: standard
gravity: [0, 0, -9.81]
links:
  - {joint: revolute, a: 0.0, alpha: -1.5707963267948966, d: 0.412, theta: 0.0, limits: [-2.96706, 2.96706]}
  - {joint: revolute, a: 0.0, alpha: 1.5707963267948966, d: 0.154, theta: 0.0, limits: [-2.96706, 2.96706]}
  - {joint: prismatic, a: 0.0203, alpha: 0.0, d: 0.0, theta: 0.0, limits: [0.3048, 1.27]}
  - {joint: revolute, a: 0.0, alpha: -1.5707963267948966, d: 0.0, theta: 0.0, limits: [-2.96706, 2.96706]}
  - {joint: revolute, a: 0.0, alpha: 1.5707963267948966, d: 0.0, theta: 0.0, limits: [-1.5708, 1.5708]}
  - {joint: revolute, a: 0.0, alpha: 0.0, d: 0.0, theta: 0.0, limits: [-2.96706, 2.96706]}
