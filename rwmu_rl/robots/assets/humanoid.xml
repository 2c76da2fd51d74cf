<!--
  rwmu humanoid: a Unitree-G1-like 29-DoF robot, our own primitive-geometry model (not Unitree's description
  and not MuJoCo Menagerie's g1.xml; no meshes).

  Figures it follows, rounded:
  * Unitree G1 product page (2024): about 1.32 m tall, about 35 kg, 29 DoF (legs 2 x 6, waist 3, arms 2 x 7).
  * Link offsets, masses and joint ranges: Unitree's public G1 29-DoF description (as carried by MuJoCo
    Menagerie's unitree_g1), rounded to centimetres, with every joint axis aligned to the pelvis frame (G1 tilts
    its hip roll and knee frames by 10 degrees so that the zero-pose leg is straight; ours is straight without
    the tilts). Hip pitch axis 0.10 m below the pelvis origin, hips 0.23 m apart, thigh 0.34 m, shank 0.30 m,
    ankle pitch to roll 0.02 m, roll axis to sole 0.035 m; feet 0.20 m x 0.07 m, reaching 0.135 m ahead of the
    ankle and 0.065 m behind it; shoulders 0.29 m above the pelvis origin, 0.2 m apart.
  * Mass: pelvis 3.8 + 2 legs x (1.35 + 1.52 + 1.70 + 1.93 + 0.07 + 0.61) + waist 0.30 + torso with head 8.3
    + 2 arms x (0.72 + 0.64 + 0.73 + 0.60 + 0.09 + 0.48 + 0.35) = 34.0 kg (Menagerie's G1: 33.3 kg).
  * Motor classes (torque limit, reflected rotor inertia used as joint armature) of Unitree's G1 actuators as
    the BeyondMimic-derived G1 configs of Isaac Lab and mjlab list them: 7520-14 (88 Nm, 0.0102 kg m^2) hip pitch/yaw and waist yaw; 7520-22
    (139 Nm, 0.0251) hip roll and knee; 2 x 5020 (50 Nm, 0.0072) ankles and waist roll/pitch; 5020 (25 Nm,
    0.0036) shoulders, elbows, wrist roll; 4010 (5 Nm, 0.0043) wrist pitch/yaw.
  * PD gains: set by HumanoidModel.kp / .kv (rwmu_rl/robots/humanoid.py) when it compiles this file; the
    kp 100 / kv 2 below are placeholders for loading the file on its own. Joint damping 0.5 Nms/rad on every
    joint is our choice (a little passive damping for the light wrist and foot links), not a G1 figure.

  Frames: x forward, y left, z up; all joints are hinges about x (roll), y (pitch) or z (yaw) of the pelvis at
  the zero pose. Feet are boxes on the ankle roll links. Robot geoms collide only with the floor (contype 1,
  conaffinity 0 vs the floor's 1/1): no self-collision. The ankle pitch links carry mass only (no collision).
-->
<mujoco model="rwmu_humanoid">
  <compiler angle="radian" inertiafromgeom="true" autolimits="true"/>
  <!-- 200 Hz physics; implicitfast integrates the actuators' kv damping implicitly; elliptic cones with a high
       impratio (as MuJoCo Menagerie's scenes) stop the slow creep of soft contacts under a standing robot. -->
  <option timestep="0.005" integrator="implicitfast" cone="elliptic" impratio="100"/>

  <default>
    <geom contype="1" conaffinity="0" friction="1.0 0.005 0.0001" condim="3" rgba="0.7 0.7 0.7 1"/>
    <joint type="hinge" damping="0.5" frictionloss="0.0"/>
    <position kp="100" kv="2"/>
    <default class="m7520_14">
      <joint armature="0.0102"/>
      <position forcerange="-88 88"/>
    </default>
    <default class="m7520_22">
      <joint armature="0.0251"/>
      <position forcerange="-139 139"/>
    </default>
    <default class="m5020x2">
      <joint armature="0.0072"/>
      <position forcerange="-50 50"/>
    </default>
    <default class="m5020">
      <joint armature="0.0036"/>
      <position forcerange="-25 25"/>
    </default>
    <default class="m4010">
      <joint armature="0.0043"/>
      <position forcerange="-5 5"/>
    </default>
    <default class="foot"><geom type="box" size="0.10 0.035 0.015" pos="0.035 0 -0.02" mass="0.61"
                                 friction="1.0 0.005 0.0001" rgba="0.2 0.2 0.2 1"/></default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.2 0.3 0.4" rgb2="0.3 0.4 0.5" width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="8 8" reflectance="0.1"/>
  </asset>

  <worldbody>
    <light pos="0 0 4" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="1" conaffinity="1"/>
    <body name="pelvis" pos="0 0 0.76">
      <freejoint name="root"/>
      <geom name="pelvis" type="box" size="0.06 0.09 0.05" pos="0 0 -0.04" mass="3.8"/>
      <site name="imu" pos="0.04 0 -0.08" size="0.01"/>

      <!-- Left leg. -->
      <body name="left_hip_pitch_link" pos="0 0.065 -0.10">
        <joint name="left_hip_pitch_joint" class="m7520_14" axis="0 1 0" range="-2.5307 2.8798"/>
        <geom type="capsule" size="0.04" fromto="0 0.01 0 0 0.05 -0.02" mass="1.35"/>
        <body name="left_hip_roll_link" pos="0 0.05 -0.03">
          <joint name="left_hip_roll_joint" class="m7520_22" axis="1 0 0" range="-0.5236 2.9671"/>
          <geom type="capsule" size="0.045" fromto="0 0 -0.01 0.025 0 -0.10" mass="1.52"/>
          <body name="left_hip_yaw_link" pos="0.025 0 -0.125">
            <joint name="left_hip_yaw_joint" class="m7520_14" axis="0 0 1" range="-2.7576 2.7576"/>
            <geom type="capsule" size="0.05" fromto="-0.005 0 -0.02 -0.02 0 -0.16" mass="1.70"/>
            <body name="left_knee_link" pos="-0.025 0 -0.18">
              <joint name="left_knee_joint" class="m7520_22" axis="0 1 0" range="-0.087267 2.8798"/>
              <geom type="capsule" size="0.04" fromto="0 0 -0.03 0 0 -0.26" mass="1.93"/>
              <body name="left_ankle_pitch_link" pos="0 0 -0.30">
                <joint name="left_ankle_pitch_joint" class="m5020x2" axis="0 1 0" range="-0.87267 0.5236"/>
                <geom type="sphere" size="0.02" mass="0.07" contype="0" conaffinity="0"/>
                <body name="left_ankle_roll_link" pos="0 0 -0.02">
                  <joint name="left_ankle_roll_joint" class="m5020x2" axis="1 0 0" range="-0.2618 0.2618"/>
                  <geom name="left_foot" class="foot"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>

      <!-- Right leg: the left one mirrored in y (roll ranges swap sign). -->
      <body name="right_hip_pitch_link" pos="0 -0.065 -0.10">
        <joint name="right_hip_pitch_joint" class="m7520_14" axis="0 1 0" range="-2.5307 2.8798"/>
        <geom type="capsule" size="0.04" fromto="0 -0.01 0 0 -0.05 -0.02" mass="1.35"/>
        <body name="right_hip_roll_link" pos="0 -0.05 -0.03">
          <joint name="right_hip_roll_joint" class="m7520_22" axis="1 0 0" range="-2.9671 0.5236"/>
          <geom type="capsule" size="0.045" fromto="0 0 -0.01 0.025 0 -0.10" mass="1.52"/>
          <body name="right_hip_yaw_link" pos="0.025 0 -0.125">
            <joint name="right_hip_yaw_joint" class="m7520_14" axis="0 0 1" range="-2.7576 2.7576"/>
            <geom type="capsule" size="0.05" fromto="-0.005 0 -0.02 -0.02 0 -0.16" mass="1.70"/>
            <body name="right_knee_link" pos="-0.025 0 -0.18">
              <joint name="right_knee_joint" class="m7520_22" axis="0 1 0" range="-0.087267 2.8798"/>
              <geom type="capsule" size="0.04" fromto="0 0 -0.03 0 0 -0.26" mass="1.93"/>
              <body name="right_ankle_pitch_link" pos="0 0 -0.30">
                <joint name="right_ankle_pitch_joint" class="m5020x2" axis="0 1 0" range="-0.87267 0.5236"/>
                <geom type="sphere" size="0.02" mass="0.07" contype="0" conaffinity="0"/>
                <body name="right_ankle_roll_link" pos="0 0 -0.02">
                  <joint name="right_ankle_roll_joint" class="m5020x2" axis="1 0 0" range="-0.2618 0.2618"/>
                  <geom name="right_foot" class="foot"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>

      <!-- Waist (yaw, roll, pitch) and torso; the torso box stands for chest, battery and head. -->
      <body name="waist_yaw_link">
        <joint name="waist_yaw_joint" class="m7520_14" axis="0 0 1" range="-2.618 2.618"/>
        <geom type="cylinder" size="0.04 0.02" pos="0 0 0.02" mass="0.21"/>
        <body name="waist_roll_link" pos="0 0 0.045">
          <joint name="waist_roll_joint" class="m5020x2" axis="1 0 0" range="-0.52 0.52"/>
          <geom type="sphere" size="0.025" mass="0.09"/>
          <body name="torso_link">
            <joint name="waist_pitch_joint" class="m5020x2" axis="0 1 0" range="-0.52 0.52"/>
            <geom name="torso" type="box" size="0.07 0.10 0.13" pos="0 0 0.17" mass="7.6"/>
            <geom name="head" type="sphere" size="0.07" pos="0 0 0.43" mass="0.7"/>

            <!-- Left arm. -->
            <body name="left_shoulder_pitch_link" pos="0 0.10 0.25">
              <joint name="left_shoulder_pitch_joint" class="m5020" axis="0 1 0" range="-3.0892 2.6704"/>
              <geom type="capsule" size="0.03" fromto="0 0.01 0 0 0.035 -0.01" mass="0.72"/>
              <body name="left_shoulder_roll_link" pos="0 0.04 -0.015">
                <joint name="left_shoulder_roll_joint" class="m5020" axis="1 0 0" range="-1.5882 2.2515"/>
                <geom type="capsule" size="0.03" fromto="0 0 -0.02 0 0.005 -0.07" mass="0.64"/>
                <body name="left_shoulder_yaw_link" pos="0 0.005 -0.10">
                  <joint name="left_shoulder_yaw_joint" class="m5020" axis="0 0 1" range="-2.618 2.618"/>
                  <geom type="capsule" size="0.03" fromto="0 0 0 0.015 0 -0.07" mass="0.73"/>
                  <body name="left_elbow_link" pos="0.015 0 -0.08">
                    <joint name="left_elbow_joint" class="m5020" axis="0 1 0" range="-1.0472 2.0944"/>
                    <geom type="capsule" size="0.025" fromto="0.01 0 0 0.09 0 -0.01" mass="0.60"/>
                    <body name="left_wrist_roll_link" pos="0.10 0 -0.01">
                      <joint name="left_wrist_roll_joint" class="m5020" axis="1 0 0" range="-1.9722 1.9722"/>
                      <geom type="capsule" size="0.02" fromto="0 0 0 0.03 0 0" mass="0.09"/>
                      <body name="left_wrist_pitch_link" pos="0.04 0 0">
                        <joint name="left_wrist_pitch_joint" class="m4010" axis="0 1 0" range="-1.6144 1.6144"/>
                        <geom type="capsule" size="0.022" fromto="0 0 0 0.04 0 0" mass="0.48"/>
                        <body name="left_wrist_yaw_link" pos="0.045 0 0">
                          <joint name="left_wrist_yaw_joint" class="m4010" axis="0 0 1" range="-1.6144 1.6144"/>
                          <geom name="left_hand" type="box" size="0.05 0.015 0.035" pos="0.06 0 0" mass="0.35"/>
                        </body>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>

            <!-- Right arm: the left one mirrored in y (roll ranges swap sign). -->
            <body name="right_shoulder_pitch_link" pos="0 -0.10 0.25">
              <joint name="right_shoulder_pitch_joint" class="m5020" axis="0 1 0" range="-3.0892 2.6704"/>
              <geom type="capsule" size="0.03" fromto="0 -0.01 0 0 -0.035 -0.01" mass="0.72"/>
              <body name="right_shoulder_roll_link" pos="0 -0.04 -0.015">
                <joint name="right_shoulder_roll_joint" class="m5020" axis="1 0 0" range="-2.2515 1.5882"/>
                <geom type="capsule" size="0.03" fromto="0 0 -0.02 0 -0.005 -0.07" mass="0.64"/>
                <body name="right_shoulder_yaw_link" pos="0 -0.005 -0.10">
                  <joint name="right_shoulder_yaw_joint" class="m5020" axis="0 0 1" range="-2.618 2.618"/>
                  <geom type="capsule" size="0.03" fromto="0 0 0 0.015 0 -0.07" mass="0.73"/>
                  <body name="right_elbow_link" pos="0.015 0 -0.08">
                    <joint name="right_elbow_joint" class="m5020" axis="0 1 0" range="-1.0472 2.0944"/>
                    <geom type="capsule" size="0.025" fromto="0.01 0 0 0.09 0 -0.01" mass="0.60"/>
                    <body name="right_wrist_roll_link" pos="0.10 0 -0.01">
                      <joint name="right_wrist_roll_joint" class="m5020" axis="1 0 0" range="-1.9722 1.9722"/>
                      <geom type="capsule" size="0.02" fromto="0 0 0 0.03 0 0" mass="0.09"/>
                      <body name="right_wrist_pitch_link" pos="0.04 0 0">
                        <joint name="right_wrist_pitch_joint" class="m4010" axis="0 1 0" range="-1.6144 1.6144"/>
                        <geom type="capsule" size="0.022" fromto="0 0 0 0.04 0 0" mass="0.48"/>
                        <body name="right_wrist_yaw_link" pos="0.045 0 0">
                          <joint name="right_wrist_yaw_joint" class="m4010" axis="0 0 1" range="-1.6144 1.6144"/>
                          <geom name="right_hand" type="box" size="0.05 0.015 0.035" pos="0.06 0 0" mass="0.35"/>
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
    </body>
  </worldbody>

  <!-- Position actuators in the profile's joint order (unitree_g1.toml `joints`); ctrlrange = joint range. -->
  <actuator>
    <position name="left_hip_pitch_joint" joint="left_hip_pitch_joint" class="m7520_14" ctrlrange="-2.5307 2.8798"/>
    <position name="left_hip_roll_joint" joint="left_hip_roll_joint" class="m7520_22" ctrlrange="-0.5236 2.9671"/>
    <position name="left_hip_yaw_joint" joint="left_hip_yaw_joint" class="m7520_14" ctrlrange="-2.7576 2.7576"/>
    <position name="left_knee_joint" joint="left_knee_joint" class="m7520_22" ctrlrange="-0.087267 2.8798"/>
    <position name="left_ankle_pitch_joint" joint="left_ankle_pitch_joint" class="m5020x2" ctrlrange="-0.87267 0.5236"/>
    <position name="left_ankle_roll_joint" joint="left_ankle_roll_joint" class="m5020x2" ctrlrange="-0.2618 0.2618"/>
    <position name="right_hip_pitch_joint" joint="right_hip_pitch_joint" class="m7520_14" ctrlrange="-2.5307 2.8798"/>
    <position name="right_hip_roll_joint" joint="right_hip_roll_joint" class="m7520_22" ctrlrange="-2.9671 0.5236"/>
    <position name="right_hip_yaw_joint" joint="right_hip_yaw_joint" class="m7520_14" ctrlrange="-2.7576 2.7576"/>
    <position name="right_knee_joint" joint="right_knee_joint" class="m7520_22" ctrlrange="-0.087267 2.8798"/>
    <position name="right_ankle_pitch_joint" joint="right_ankle_pitch_joint" class="m5020x2" ctrlrange="-0.87267 0.5236"/>
    <position name="right_ankle_roll_joint" joint="right_ankle_roll_joint" class="m5020x2" ctrlrange="-0.2618 0.2618"/>
    <position name="waist_yaw_joint" joint="waist_yaw_joint" class="m7520_14" ctrlrange="-2.618 2.618"/>
    <position name="waist_roll_joint" joint="waist_roll_joint" class="m5020x2" ctrlrange="-0.52 0.52"/>
    <position name="waist_pitch_joint" joint="waist_pitch_joint" class="m5020x2" ctrlrange="-0.52 0.52"/>
    <position name="left_shoulder_pitch_joint" joint="left_shoulder_pitch_joint" class="m5020" ctrlrange="-3.0892 2.6704"/>
    <position name="left_shoulder_roll_joint" joint="left_shoulder_roll_joint" class="m5020" ctrlrange="-1.5882 2.2515"/>
    <position name="left_shoulder_yaw_joint" joint="left_shoulder_yaw_joint" class="m5020" ctrlrange="-2.618 2.618"/>
    <position name="left_elbow_joint" joint="left_elbow_joint" class="m5020" ctrlrange="-1.0472 2.0944"/>
    <position name="left_wrist_roll_joint" joint="left_wrist_roll_joint" class="m5020" ctrlrange="-1.9722 1.9722"/>
    <position name="left_wrist_pitch_joint" joint="left_wrist_pitch_joint" class="m4010" ctrlrange="-1.6144 1.6144"/>
    <position name="left_wrist_yaw_joint" joint="left_wrist_yaw_joint" class="m4010" ctrlrange="-1.6144 1.6144"/>
    <position name="right_shoulder_pitch_joint" joint="right_shoulder_pitch_joint" class="m5020" ctrlrange="-3.0892 2.6704"/>
    <position name="right_shoulder_roll_joint" joint="right_shoulder_roll_joint" class="m5020" ctrlrange="-2.2515 1.5882"/>
    <position name="right_shoulder_yaw_joint" joint="right_shoulder_yaw_joint" class="m5020" ctrlrange="-2.618 2.618"/>
    <position name="right_elbow_joint" joint="right_elbow_joint" class="m5020" ctrlrange="-1.0472 2.0944"/>
    <position name="right_wrist_roll_joint" joint="right_wrist_roll_joint" class="m5020" ctrlrange="-1.9722 1.9722"/>
    <position name="right_wrist_pitch_joint" joint="right_wrist_pitch_joint" class="m4010" ctrlrange="-1.6144 1.6144"/>
    <position name="right_wrist_yaw_joint" joint="right_wrist_yaw_joint" class="m4010" ctrlrange="-1.6144 1.6144"/>
  </actuator>
</mujoco>
