<!--
  rwmu quadruped: an ANYmal-D-like 12-DoF robot, our own primitive-geometry model (not ANYbotics' model).

  Approximate public ANYmal D figures it follows (ANYbotics product sheet, ~2021; rounded): about 50 kg,
  thigh and shank about 0.3 m, body about 0.6 m x 0.4 m at the hips, drive peak torque about 85 Nm.
  Mass: base 32.5 kg + 4 legs x (hip 1.7 + thigh 1.9 + shank 0.7 + foot 0.075) kg = 50.0 kg.
  PD gains kp 80 Nm/rad, kv 2 Nms/rad as legged_gym's ANYmal C config (anymal_c_rough_config.py).
  Frames: x forward, y left, z up. HAA about x, HFE and KFE about y. Knees in an "X" (front knees back,
  hind knees forward) with the legged_gym default pose HFE +-0.4, KFE -+0.8 rad.
  Robot geoms collide only with the world (contype 1, conaffinity 0 vs the floor's 1/1): no self-collision.
-->
<mujoco model="rwmu_quadruped">
  <compiler angle="radian" inertiafromgeom="true" autolimits="true"/>
  <!-- 200 Hz physics; implicitfast integrates the actuators' kv damping implicitly. Elliptic cone, impratio 100
       (as MuJoCo Menagerie's unitree_go2 scene) stop the slow foot creep of soft contacts under a standing robot. -->
  <option timestep="0.005" integrator="implicitfast" cone="elliptic" impratio="100"/>

  <default>
    <geom contype="1" conaffinity="0" friction="1.0 0.005 0.0001" condim="3"/>
    <joint type="hinge" armature="0.03" damping="0.1" frictionloss="0.0"/>
    <!-- kp/kv: legged_gym ANYmal C; forcerange: ~ANYdrive peak torque (rounded down to 80 Nm). -->
    <position kp="80" kv="2" forcerange="-80 80"/>
    <default class="haa"><joint axis="1 0 0" range="-0.72 0.72"/></default>
    <default class="hfe"><joint axis="0 1 0" range="-1.6 1.6"/></default>
    <default class="kfe_front"><joint axis="0 1 0" range="-2.7 0.1"/></default>
    <default class="kfe_hind"><joint axis="0 1 0" range="-0.1 2.7"/></default>
    <default class="hip"><geom type="capsule" size="0.05" mass="1.7" rgba="0.3 0.3 0.3 1"/></default>
    <default class="thigh"><geom type="capsule" size="0.04" mass="1.9" rgba="0.8 0.4 0.1 1"/></default>
    <default class="shank"><geom type="capsule" size="0.025" mass="0.7" rgba="0.3 0.3 0.3 1"/></default>
    <default class="foot"><geom type="sphere" size="0.03" mass="0.075" rgba="0.1 0.1 0.1 1"/></default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.2 0.3 0.4" rgb2="0.3 0.4 0.5" width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="8 8" reflectance="0.1"/>
  </asset>

  <worldbody>
    <light pos="0 0 4" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="1" conaffinity="1"/>
    <body name="base" pos="0 0 0.585">
      <freejoint name="root"/>
      <geom name="base" type="box" size="0.30 0.12 0.09" mass="32.5" rgba="0.9 0.9 0.9 1"/>
      <site name="imu" pos="0 0 0" size="0.01"/>

      <body name="LF_HIP" pos="0.30 0.10 0">
        <joint name="LF_HAA" class="haa"/>
        <geom name="LF_HIP" class="hip" fromto="0 0 0 0.06 0.09 0"/>
        <body name="LF_THIGH" pos="0.06 0.09 0">
          <joint name="LF_HFE" class="hfe"/>
          <geom name="LF_THIGH" class="thigh" fromto="0 0 0 0 0 -0.3"/>
          <body name="LF_SHANK" pos="0 0 -0.3">
            <joint name="LF_KFE" class="kfe_front"/>
            <geom name="LF_SHANK" class="shank" fromto="0 0 0 0 0 -0.27"/>
            <geom name="LF_FOOT" class="foot" pos="0 0 -0.3"/>
            <site name="LF_FOOT" pos="0 0 -0.3" size="0.01"/>
          </body>
        </body>
      </body>

      <body name="RF_HIP" pos="0.30 -0.10 0">
        <joint name="RF_HAA" class="haa"/>
        <geom name="RF_HIP" class="hip" fromto="0 0 0 0.06 -0.09 0"/>
        <body name="RF_THIGH" pos="0.06 -0.09 0">
          <joint name="RF_HFE" class="hfe"/>
          <geom name="RF_THIGH" class="thigh" fromto="0 0 0 0 0 -0.3"/>
          <body name="RF_SHANK" pos="0 0 -0.3">
            <joint name="RF_KFE" class="kfe_front"/>
            <geom name="RF_SHANK" class="shank" fromto="0 0 0 0 0 -0.27"/>
            <geom name="RF_FOOT" class="foot" pos="0 0 -0.3"/>
            <site name="RF_FOOT" pos="0 0 -0.3" size="0.01"/>
          </body>
        </body>
      </body>

      <body name="LH_HIP" pos="-0.30 0.10 0">
        <joint name="LH_HAA" class="haa"/>
        <geom name="LH_HIP" class="hip" fromto="0 0 0 -0.06 0.09 0"/>
        <body name="LH_THIGH" pos="-0.06 0.09 0">
          <joint name="LH_HFE" class="hfe"/>
          <geom name="LH_THIGH" class="thigh" fromto="0 0 0 0 0 -0.3"/>
          <body name="LH_SHANK" pos="0 0 -0.3">
            <joint name="LH_KFE" class="kfe_hind"/>
            <geom name="LH_SHANK" class="shank" fromto="0 0 0 0 0 -0.27"/>
            <geom name="LH_FOOT" class="foot" pos="0 0 -0.3"/>
            <site name="LH_FOOT" pos="0 0 -0.3" size="0.01"/>
          </body>
        </body>
      </body>

      <body name="RH_HIP" pos="-0.30 -0.10 0">
        <joint name="RH_HAA" class="haa"/>
        <geom name="RH_HIP" class="hip" fromto="0 0 0 -0.06 -0.09 0"/>
        <body name="RH_THIGH" pos="-0.06 -0.09 0">
          <joint name="RH_HFE" class="hfe"/>
          <geom name="RH_THIGH" class="thigh" fromto="0 0 0 0 0 -0.3"/>
          <body name="RH_SHANK" pos="0 0 -0.3">
            <joint name="RH_KFE" class="kfe_hind"/>
            <geom name="RH_SHANK" class="shank" fromto="0 0 0 0 0 -0.27"/>
            <geom name="RH_FOOT" class="foot" pos="0 0 -0.3"/>
            <site name="RH_FOOT" pos="0 0 -0.3" size="0.01"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <!-- Position actuators in the profile's joint order (anymal_d.toml `joints`). -->
  <actuator>
    <position name="LF_HAA" joint="LF_HAA" ctrlrange="-0.72 0.72"/>
    <position name="LF_HFE" joint="LF_HFE" ctrlrange="-1.6 1.6"/>
    <position name="LF_KFE" joint="LF_KFE" ctrlrange="-2.7 0.1"/>
    <position name="RF_HAA" joint="RF_HAA" ctrlrange="-0.72 0.72"/>
    <position name="RF_HFE" joint="RF_HFE" ctrlrange="-1.6 1.6"/>
    <position name="RF_KFE" joint="RF_KFE" ctrlrange="-2.7 0.1"/>
    <position name="LH_HAA" joint="LH_HAA" ctrlrange="-0.72 0.72"/>
    <position name="LH_HFE" joint="LH_HFE" ctrlrange="-1.6 1.6"/>
    <position name="LH_KFE" joint="LH_KFE" ctrlrange="-0.1 2.7"/>
    <position name="RH_HAA" joint="RH_HAA" ctrlrange="-0.72 0.72"/>
    <position name="RH_HFE" joint="RH_HFE" ctrlrange="-1.6 1.6"/>
    <position name="RH_KFE" joint="RH_KFE" ctrlrange="-0.1 2.7"/>
  </actuator>

  <keyframe>
    <!-- Standing: legged_gym ANYmal default joint angles; base so the feet start 2 mm above the floor
         (2 x 0.3 cos 0.4 + 0.03 = 0.583 m). It settles at about 0.56 m (knees sag ~0.15 rad under kp 80). -->
    <key name="stand" qpos="0 0 0.585 1 0 0 0
                            0 0.4 -0.8  0 0.4 -0.8  0 -0.4 0.8  0 -0.4 0.8"
         ctrl="0 0.4 -0.8  0 0.4 -0.8  0 -0.4 0.8  0 -0.4 0.8"/>
  </keyframe>
</mujoco>
