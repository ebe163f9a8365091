<!-- A 3-DOF arm in the layout of mujoco_menagerie: position servos (replaced by torque motors in the
     plant), armature on the joints, damping from the defaults, degrees, a fixed base. -->
<mujoco model="arm3">
  <compiler angle="degree" autolimits="true" inertiafromgeom="false"/>
  <option timestep="0.002"/>
  <default>
    <joint damping="0.3"/>
    <position kp="200"/>
  </default>
  <worldbody>
    <body name="base" pos="0 0 0.1">
      <inertial pos="0 0 0" mass="3.0" diaginertia="0.004 0.004 0.004"/>
      <geom type="cylinder" size="0.05 0.05"/>
      <body name="link1" pos="0 0 0.05">
        <joint name="j1" axis="0 0 1" range="-170 170" armature="0.05"/>
        <inertial pos="0 0 0.1" mass="2.0" diaginertia="0.02 0.02 0.004"/>
        <geom type="capsule" fromto="0 0 0 0 0 0.2" size="0.04"/>
        <body name="link2" pos="0 0 0.2" euler="90 0 0">
          <joint name="j2" axis="0 0 1" range="-120 120" armature="0.05"/>
          <inertial pos="0.15 0 0" mass="1.5" diaginertia="0.002 0.015 0.015"/>
          <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.035"/>
          <body name="link3" pos="0.3 0 0">
            <joint name="j3" axis="0 0 1" range="-150 150" armature="0.02"/>
            <inertial pos="0.12 0.01 0" mass="0.8" fullinertia="0.0008 0.006 0.006 0.0001 0 0"/>
            <geom type="capsule" fromto="0 0 0 0.25 0 0" size="0.03"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <position name="a1" joint="j1" forcerange="-60 60"/>
    <position name="a2" joint="j2" forcerange="-60 60"/>
    <position name="a3" joint="j3" forcerange="-20 20"/>
  </actuator>
</mujoco>
