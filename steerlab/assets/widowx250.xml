<!--
  WidowX 250 6DOF (Trossen wx250s) built from primitives for steerlab.
  Joint offsets, axes, ranges and link masses follow the Interbotix URDF / MuJoCo
  Menagerie model (see README.md in this folder for every number's source).
  Base frame: origin on the table under the waist axis, x forward, y left, z up.
  The tool site is the URDF's ee_gripper_link: 0.093575 m past the wrist_rotate joint.
  Collision bits: arm geoms have contype 2 / conaffinity 1, so the arm touches the
  world and objects (contype 1, conaffinity 3) but never itself.
-->
<mujoco model="widowx250">
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="wx">
      <joint frictionloss="0.1" armature="0.1"/>
      <position kp="50" dampratio="0.95" forcerange="-35 35" inheritrange="1"/>
      <geom contype="2" conaffinity="1" rgba="0.16 0.16 0.18 1" friction="1 0.005 0.0001"/>
      <default class="wx_light">
        <geom rgba="0.55 0.55 0.6 1"/>
      </default>
      <default class="wx_pad">
        <geom type="box" size="0.017 0.005 0.013" friction="1.5 0.02 0.0005" condim="4"
              solref="0.004 1" solimp="0.95 0.99 0.001" rgba="0.35 0.35 0.38 1" priority="1"/>
      </default>
      <default class="wx_finger">
        <joint type="slide" frictionloss="0.05" armature="0.05" damping="1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="base_link" childclass="wx">
      <inertial pos="-0.02 0 0.03" mass="0.539" diaginertia="0.0025 0.0025 0.0035"/>
      <geom name="base" type="box" size="0.07 0.07 0.018" pos="-0.02 0 0.018"/>
      <geom name="base_top" type="cylinder" size="0.05 0.018" pos="0 0 0.054" class="wx_light"/>
      <body name="shoulder_link" pos="0 0 0.072" gravcomp="1">
        <inertial pos="0 0 0.02" mass="0.481" diaginertia="0.0009 0.0009 0.0006"/>
        <joint name="waist" axis="0 0 1" range="-3.14158 3.14158"/>
        <geom name="shoulder" type="box" size="0.03 0.045 0.02" pos="0 0 0.02" contype="0" conaffinity="0"/>
        <body name="upper_arm_link" pos="0 0 0.03865" gravcomp="1">
          <inertial pos="0.025 0 0.125" mass="0.431" diaginertia="0.0024 0.0024 0.0002"/>
          <joint name="shoulder" axis="0 1 0" range="-1.88496 1.98968"/>
          <geom name="upper_arm" type="capsule" fromto="0 0 0 0.04975 0 0.25" size="0.022"/>
          <geom name="shoulder_motor" type="cylinder" size="0.025 0.035" zaxis="0 1 0" class="wx_light"
                contype="0" conaffinity="0"/>
          <body name="upper_forearm_link" pos="0.04975 0 0.25" gravcomp="1">
            <inertial pos="0.09 0 0" mass="0.235" diaginertia="0.0001 0.0007 0.0007"/>
            <joint name="elbow" axis="0 1 0" range="-2.14675 1.6057"/>
            <geom name="upper_forearm" type="capsule" fromto="0 0 0 0.175 0 0" size="0.02"/>
            <geom name="elbow_motor" type="cylinder" size="0.022 0.03" zaxis="0 1 0" class="wx_light"
                  contype="0" conaffinity="0"/>
            <body name="lower_forearm_link" pos="0.175 0 0" gravcomp="1">
              <inertial pos="0.04 0 0" mass="0.221" diaginertia="0.0001 0.0003 0.0003"/>
              <joint name="forearm_roll" axis="1 0 0" range="-3.14158 3.14158"/>
              <geom name="lower_forearm" type="capsule" fromto="0.005 0 0 0.075 0 0" size="0.019"/>
              <body name="wrist_link" pos="0.075 0 0" gravcomp="1">
                <inertial pos="0.03 0 0" mass="0.085" diaginertia="0.00003 0.00004 0.00004"/>
                <joint name="wrist_angle" axis="0 1 0" range="-1.74533 2.14675"/>
                <geom name="wrist" type="capsule" fromto="0.005 0 0 0.05 0 0" size="0.018" class="wx_light"/>
                <body name="gripper_link" pos="0.065 0 0" gravcomp="1">
                  <inertial pos="0.035 0 0" mass="0.110" diaginertia="0.0001 0.00008 0.00008"/>
                  <joint name="wrist_rotate" axis="1 0 0" range="-3.14158 3.14158"/>
                  <geom name="palm" type="box" size="0.027 0.036 0.018" pos="0.038 0 0"/>
                  <geom name="palm_mark" type="box" size="0.004 0.025 0.019" pos="0.06 0 0" class="wx_light"
                        contype="0" conaffinity="0"/>
                  <site name="tool" pos="0.093575 0 0" size="0.004" rgba="1 0 0 0.5" group="4"/>
                  <body name="left_finger_link" pos="0.066 0 0" gravcomp="1">
                    <inertial pos="0.02 0.008 0" mass="0.0162" diaginertia="0.000003 0.000003 0.000003"/>
                    <joint name="left_finger" axis="0 1 0" range="0.015 0.037" class="wx_finger"/>
                    <geom name="left_pad" class="wx_pad" pos="0.023 0.005 0"/>
                    <geom name="left_stalk" type="box" size="0.004 0.006 0.01" pos="0.003 0.012 0"/>
                  </body>
                  <body name="right_finger_link" pos="0.066 0 0" gravcomp="1">
                    <inertial pos="0.02 -0.008 0" mass="0.0162" diaginertia="0.000003 0.000003 0.000003"/>
                    <joint name="right_finger" axis="0 1 0" range="-0.037 -0.015" class="wx_finger"/>
                    <geom name="right_pad" class="wx_pad" pos="0.023 -0.005 0"/>
                    <geom name="right_stalk" type="box" size="0.004 0.006 0.01" pos="0.003 -0.012 0"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <contact>
    <exclude body1="base_link" body2="shoulder_link"/>
  </contact>

  <equality>
    <joint joint1="left_finger" joint2="right_finger" polycoef="0 -1 0 0 0" solref="0.005 1"/>
  </equality>

  <actuator>
    <position class="wx" name="waist" joint="waist"/>
    <position class="wx" name="shoulder" joint="shoulder"/>
    <position class="wx" name="elbow" joint="elbow"/>
    <position class="wx" name="forearm_roll" joint="forearm_roll"/>
    <position class="wx" name="wrist_angle" joint="wrist_angle"/>
    <position class="wx" name="wrist_rotate" joint="wrist_rotate"/>
    <position class="wx" name="gripper" joint="left_finger" kp="1000" dampratio="1" forcerange="-12 12"/>
  </actuator>
</mujoco>
