<!-- The paper's 2-DOF arm as MJCF: the same two rigid links as paper-2link.urdf (see there
     for the numbers), in the vertical x-z plane with gravity 9.8 m/s^2 along -z; joints turn
     about -y. No damping or friction here: the plant sets them per joint. RK4, like the
     closed-form plant; the plant sets the time step to its sub-step. -->
<mujoco model="paper_2link">
  <compiler angle="radian" autolimits="true"/>
  <option gravity="0 0 -9.8" integrator="RK4" timestep="1e-4"/>
  <worldbody>
    <body name="link1">
      <joint name="joint1" type="hinge" axis="0 -1 0"/>
      <inertial pos="0.5 0 0" mass="1.0" diaginertia="0.001 0.08333333333333333 0.08333333333333333"/>
      <body name="link2" pos="1.0 0 0">
        <joint name="joint2" type="hinge" axis="0 -1 0"/>
        <inertial pos="1.0 0 0" mass="3.0" diaginertia="0.001 0.4 0.4"/>
      </body>
    </body>
  </worldbody>
</mujoco>
