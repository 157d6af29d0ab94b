<?xml version="1.0"?>
<!-- The paper's 2-DOF arm (eqs 1-4) as two rigid links in the vertical x-z plane; gravity is
     -z (9.8 m/s^2, give it to the loader), both joints turn about -y so that q = 0 points the
     arm along +x and positive q lifts it: the closed form with `gravity: physical`.
     Link 1: m1 = 1 kg, l1 = 1 m, centre of mass lc1 = 0.5 m, I1 = 1/12 kg m^2 about its
     centre of mass. Link 2 with the paper's 2 kg load as one body: me = 3 kg at lce = 1 m,
     Ie = 2/5 kg m^2 about its centre of mass. The inertias about the link's own axis (x) play
     no part in planar motion; 1e-3 kg m^2 keeps each inertia tensor physical. -->
<robot name="paper_2link">
  <link name="base"/>
  <joint name="joint1" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1e3" upper="1e3" effort="1e3" velocity="1e3"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.08333333333333333" iyz="0"
               izz="0.08333333333333333"/>
    </inertial>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="1.0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1e3" upper="1e3" effort="1e3" velocity="1e3"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="1.0 0 0" rpy="0 0 0"/>
      <mass value="3.0"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.4" iyz="0" izz="0.4"/>
    </inertial>
  </link>
</robot>
