<!--
  rwmu arm7: a Franka-Panda-like 7-DoF arm, our own primitive-geometry model (not Franka Emika's meshes).

  Approximate public Panda figures it follows (Franka Emika Panda datasheet / DH table, rounded):
  kinematics as the Panda's modified DH parameters, d1 0.333, d3 0.316, a3 0.0825, a4 -0.0825, d5 0.384,
  a6 0.088, d_flange 0.107 m, TCP 0.1034 m beyond the flange (hand + fingers); body frames follow MuJoCo
  Menagerie's franka_emika_panda layout (every joint about its local z). Joint limits (rad): the datasheet's
  q1, q3, q5, q7 +-2.8973; q2 +-1.7628; q4 -3.0718..-0.0698; q6 -0.0175..3.7525. Link masses (kg) rounded
  from the published Panda inertial identification: 4.97, 0.65, 3.23, 3.59, 1.23, 1.67, 0.74, hand 0.73.
  Torque limits 87 Nm (joints 1-4) and 12 Nm (joints 5-7), the datasheet's. PD gains kp 4500/4500/3500/3500/
  2000/2000/2000 Nm/rad with kv = kp/10, armature 0.1 kg m^2, joint damping 1 Nms/rad: MuJoCo Menagerie's panda.
  Every link is gravity compensated (gravcomp="1"), as the Panda's own controller does; so the PD targets are
  reached without steady-state sag.
  Frames: x forward, y left, z up; fixed base at the origin. Robot geoms collide only with the floor (contype 1,
  conaffinity 0 vs the floor's 1/1): no self-collision.
-->
<mujoco model="rwmu_arm7">
  <compiler angle="radian" inertiafromgeom="true" autolimits="true"/>
  <!-- 500 Hz physics; implicitfast integrates the actuators' kv damping implicitly. -->
  <option timestep="0.002" integrator="implicitfast"/>

  <default>
    <geom type="capsule" contype="1" conaffinity="0" condim="3" rgba="0.9 0.9 0.9 1"/>
    <joint type="hinge" axis="0 0 1" armature="0.1" damping="1.0"/>
    <default class="big"><position kp="4500" kv="450" forcerange="-87 87" inheritrange="1"/></default>
    <default class="mid"><position kp="3500" kv="350" forcerange="-87 87" inheritrange="1"/></default>
    <default class="small"><position kp="2000" kv="200" forcerange="-12 12" inheritrange="1"/></default>
  </default>

  <worldbody>
    <light pos="0 0 3" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="0 0 0.05" contype="1" conaffinity="1" rgba="0.3 0.4 0.5 1"/>
    <body name="link0">
      <geom name="link0" fromto="0 0 0.05 0 0 0.14" size="0.07" mass="2.8"/>
      <body name="link1" pos="0 0 0.333" gravcomp="1">
        <joint name="panda_joint1" range="-2.8973 2.8973"/>
        <geom name="link1" fromto="0 0 -0.17 0 0 -0.02" size="0.065" mass="4.97"/>
        <body name="link2" quat="1 -1 0 0" gravcomp="1">
          <joint name="panda_joint2" range="-1.7628 1.7628"/>
          <geom name="link2" fromto="0 0 0 0 -0.12 0" size="0.065" mass="0.65"/>
          <body name="link3" pos="0 -0.316 0" quat="1 1 0 0" gravcomp="1">
            <joint name="panda_joint3" range="-2.8973 2.8973"/>
            <geom name="link3" fromto="0 0 -0.14 0.0825 0 0" size="0.06" mass="3.23"/>
            <body name="link4" pos="0.0825 0 0" quat="1 1 0 0" gravcomp="1">
              <joint name="panda_joint4" range="-3.0718 -0.0698"/>
              <geom name="link4" fromto="0 0 0 -0.0825 0.12 0" size="0.06" mass="3.59"/>
              <body name="link5" pos="-0.0825 0.384 0" quat="1 -1 0 0" gravcomp="1">
                <joint name="panda_joint5" range="-2.8973 2.8973"/>
                <geom name="link5" fromto="0 0 -0.25 0 0 -0.02" size="0.05" mass="1.23"/>
                <body name="link6" quat="1 1 0 0" gravcomp="1">
                  <joint name="panda_joint6" range="-0.0175 3.7525"/>
                  <geom name="link6" fromto="0 0 0 0.088 0 0" size="0.045" mass="1.67"/>
                  <body name="link7" pos="0.088 0 0" quat="1 1 0 0" gravcomp="1">
                    <joint name="panda_joint7" range="-2.8973 2.8973"/>
                    <geom name="link7" fromto="0 0 0 0 0 0.08" size="0.04" mass="0.74"/>
                    <!-- Hand: the flange 0.107 m along z, turned -45 deg about z as the Panda's hand mounts. -->
                    <body name="hand" pos="0 0 0.107" quat="0.9238795 0 0 -0.3826834" gravcomp="1">
                      <geom name="hand" fromto="0 -0.08 0.03 0 0.08 0.03" size="0.025" mass="0.73"/>
                      <!-- TCP frame (between the fingertips): z is the approach direction. -->
                      <body name="ee" pos="0 0 0.1034">
                        <site name="ee" size="0.01" rgba="1 0 0 1"/>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="panda_joint1" joint="panda_joint1" class="big"/>
    <position name="panda_joint2" joint="panda_joint2" class="big"/>
    <position name="panda_joint3" joint="panda_joint3" class="mid"/>
    <position name="panda_joint4" joint="panda_joint4" class="mid"/>
    <position name="panda_joint5" joint="panda_joint5" class="small"/>
    <position name="panda_joint6" joint="panda_joint6" class="small"/>
    <position name="panda_joint7" joint="panda_joint7" class="small"/>
  </actuator>
</mujoco>
