<mujoco model="nasa_fts">
  <!--
    NASA Flight Telerobotic Servicer (FTS / "Tinman" concept): body, two 7-DOF arms with parallel
    grippers, a pan/tilt head, an auxiliary camera mast, two work-site lights, and a grapple fixture
    at the back that the Shuttle RMS end effector holds. Primitives only.

    The seed has NO FTS geometry (DIGEST 0.1): two arms (WH-18, L1944), 7 DOF per arm (WH-25, L1981),
    a head camera, left/right wrist cameras and an auxiliary camera (WH-18), mounted on the RMS end
    effector (WH-01, L1930) are all it says. Every dimension and mass below is an assumption informed by
    public descriptions of the FTS (7-DOF arms about 1.7 m long); README.md lists them.

    Frames: the root body fts_base has its origin at the grapple interface (the face the RMS end
    effector closes on), x forward (the way the FTS faces and reaches), y to the FTS's left, z up.
    Attach it to the RMS body rms_ee_attach with identity pose. Site fts_body is the body-box centre,
    0.6 m in front of the interface, same axes.

    Arms: zero pose is straight forward (+x). The right arm is the mirror image of the left: its yaw and
    roll axes are negated, so equal joint values give mirror-symmetric poses, and for both arms
      shoulder_yaw   + swings the arm outboard       shoulder_pitch + raises the arm
      elbow_pitch    + bends the forearm up          wrist_pitch    + raises the gripper
      wrist_yaw      + turns the gripper outboard    *_roll         right-handed about the link axis
                                                                    (left arm; mirrored on the right)
    Grippers: driven slide fts_<side>_gripper, 0 = closed, 0.05 m per finger open (4 in total opening,
    like the JSC lab TRI EP100/30, JL-05 L3373); the second finger is the follower joint
    fts_<side>_gripper_follower, tied to the driven one by an equality (no actuator of its own).
    Tool sites fts_<side>_tool: between the fingertips, z along the approach axis.
    Head: fts_head_pan about z (+ turns left), fts_head_tilt about +y (+ looks down). Camera fts_head looks
    along head +x (MuJoCo cameras look down their -z axis; xyaxes set so image up is head +z).

    Names: elements here are named WITHOUT the "fts_" stem ("base", "left_shoulder_yaw", "head", ...).
    Every scene attaches this file with prefix "fts_", which gives the exact names used everywhere else
    (fts_base, fts_left_shoulder_yaw, fts_head, ...); the comments here use the full names.

    No keyframe here (keyframes live in the scenes; see ../spar_srms/srms.xml for why).
  -->
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="servicer">
      <joint type="hinge" damping="0" frictionloss="0"/>
      <position ctrllimited="true" inheritrange="1"/>
      <default class="visual">
        <geom contype="0" conaffinity="0" group="2" density="0" material="white"/>
      </default>
      <!-- Collision bits: see robots/README.md. FTS body/head = 4 (bay, RMS, ORUs), left arm = 8 and
           right arm = 16 (bay, RMS, the other arm, ORUs). An arm does not collide with the FTS body. -->
      <default class="collision">
        <geom group="3" contype="4" conaffinity="35" density="0"/>
        <default class="collision_left">
          <geom contype="8" conaffinity="51" friction="1.0 0.02 0.001"/>
        </default>
        <default class="collision_right">
          <geom contype="16" conaffinity="43" friction="1.0 0.02 0.001"/>
        </default>
      </default>
      <!-- Servo classes. kp/kv/forcerange must equal control.toml. armature = motor inertia reflected
           through ~100:1 harmonic drives (assumption). kv is about critical damping (zeta ~ 1) at the largest
           joint inertia over the workspace with an empty gripper; shoulder/elbow/wrist carry extra damping so
           that a 20 kg ORU in the gripper still gives zeta ~ 0.5-0.7 (README, "Servo tuning"). -->
      <default class="shoulder">
        <joint armature="2.0"/>
        <position kp="3000" kv="700" forcerange="-250 250"/>
      </default>
      <default class="upper_arm_roll">
        <joint armature="0.5"/>
        <position kp="400" kv="80" forcerange="-80 80"/>
      </default>
      <default class="elbow">
        <joint armature="1.0"/>
        <position kp="1500" kv="250" forcerange="-150 150"/>
      </default>
      <default class="forearm_roll">
        <joint armature="0.5"/>
        <position kp="400" kv="32" forcerange="-80 80"/>
      </default>
      <default class="wrist">
        <joint armature="0.3"/>
        <position kp="200" kv="25" forcerange="-60 60"/>
      </default>
      <default class="head">
        <joint armature="0.2"/>
        <position kp="150" kv="13" forcerange="-30 30"/>
      </default>
      <default class="gripper">
        <joint type="slide" armature="0.5" range="0 0.05"/>
        <position kp="2000" kv="110" forcerange="-300 300"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="white" rgba="0.90 0.90 0.88 1"/>
    <material name="gold" rgba="0.83 0.64 0.26 1" specular="0.6" shininess="0.6"/>
    <material name="metal" rgba="0.55 0.56 0.60 1"/>
    <material name="dark" rgba="0.10 0.10 0.11 1"/>
    <material name="lens" rgba="0.05 0.08 0.15 1" specular="0.9"/>
    <material name="lamp" rgba="1.0 0.95 0.75 1" emission="0.8"/>
    <!-- Issue 20's recognisable visuals (visual geoms only; the physics is the collision geoms and the inertials):
         dark joint drives between white links, a coloured band on each arm (left blue, right orange, as the
         station's L and R), yellow EVA handrails, a dark equipment face on the body. -->
    <material name="joint" rgba="0.30 0.32 0.36 1" specular="0.4"/>
    <material name="band_left" rgba="0.20 0.42 0.90 1"/>
    <material name="band_right" rgba="0.95 0.45 0.12 1"/>
    <material name="handrail" rgba="0.95 0.80 0.10 1"/>
    <material name="equipment" rgba="0.22 0.24 0.28 1" specular="0.3"/>
  </asset>

  <worldbody>
    <body name="base" childclass="servicer">
      <inertial pos="0.55 0 0" mass="383" diaginertia="52 45 33"/>
      <!-- Grapple fixture: the pin reaches back inside the RMS snare end effector (TR-02). -->
      <geom name="grapple_pin" class="visual" type="cylinder" fromto="-0.28 0 0 0 0 0" size="0.035"
            material="metal"/>
      <geom name="grapple_plate" class="visual" type="box" pos="0.015 0 0" size="0.015 0.2 0.2"
            material="metal"/>
      <geom name="mount_standoff" class="visual" type="box" pos="0.165 0 0" size="0.135 0.15 0.15"
            material="metal"/>
      <!-- Body 1.0 m high x 0.8 m wide x 0.6 m deep (assumption). -->
      <geom name="body_box" class="visual" type="box" pos="0.6 0 0" size="0.3 0.4 0.5" material="gold"/>
      <geom name="body_panel" class="visual" type="box" pos="0.905 0 -0.1" size="0.005 0.3 0.3" material="equipment"/>
      <geom name="body_top_plate" class="visual" type="box" pos="0.6 0 0.505" size="0.29 0.39 0.005"/>
      <geom name="body_handrail_left" class="visual" type="box" pos="0.6 0.3 0.545" size="0.22 0.012 0.012"
            material="handrail"/>
      <geom name="body_handrail_right" class="visual" type="box" pos="0.6 -0.3 0.545" size="0.22 0.012 0.012"
            material="handrail"/>
      <geom name="body_edge_fl" class="visual" type="box" pos="0.9 0.4 0" size="0.012 0.012 0.5" material="joint"/>
      <geom name="body_edge_fr" class="visual" type="box" pos="0.9 -0.4 0" size="0.012 0.012 0.5" material="joint"/>
      <geom name="body_edge_al" class="visual" type="box" pos="0.3 0.4 0" size="0.012 0.012 0.5" material="joint"/>
      <geom name="body_edge_ar" class="visual" type="box" pos="0.3 -0.4 0" size="0.012 0.012 0.5" material="joint"/>
      <geom name="body_collision" class="collision" type="box" pos="0.6 0 0" size="0.3 0.4 0.5"/>
      <geom name="left_shoulder_mount" class="visual" type="cylinder" fromto="0.75 0.38 0.3 0.75 0.47 0.3"
            size="0.07" material="metal"/>
      <geom name="right_shoulder_mount" class="visual" type="cylinder"
            fromto="0.75 -0.38 0.3 0.75 -0.47 0.3" size="0.07" material="metal"/>
      <site name="body" pos="0.6 0 0" size="0.02" group="4"/>

      <!-- Work-site lights (WH-22 (d), L1971: the panel switches "FTS work-site lighting"). -->
      <geom name="worklight_left_lamp" class="visual" type="box" pos="0.915 0.28 0.38" size="0.015 0.06 0.04"
            material="lamp"/>
      <geom name="worklight_right_lamp" class="visual" type="box" pos="0.915 -0.28 0.38"
            size="0.015 0.06 0.04" material="lamp"/>
      <light name="worklight_left" pos="0.94 0.28 0.38" dir="1 0 -0.7" directional="false" castshadow="false"
             cutoff="50" exponent="2" diffuse="0.4 0.4 0.37" specular="0.1 0.1 0.1" attenuation="1 0 0"/>
      <light name="worklight_right" pos="0.94 -0.28 0.38" dir="1 0 -0.7" directional="false" castshadow="false"
             cutoff="50" exponent="2" diffuse="0.4 0.4 0.37" specular="0.1 0.1 0.1" attenuation="1 0 0"/>

      <!-- Auxiliary camera (WH-18) on a short mast at the front right corner of the body top, looking at the
           work area about 1.4 m in front of and 0.5 m below the body centre. -->
      <geom name="aux_mast" class="visual" type="cylinder" fromto="0.84 -0.36 0.5 0.84 -0.36 1.06" size="0.025"
            material="metal"/>
      <geom name="aux_camera_housing" class="visual" type="box" pos="0.84 -0.36 1.1" size="0.07 0.05 0.05"
            material="dark"/>
      <camera name="aux" pos="0.92 -0.36 1.1" xyaxes="0.3110 -0.9504 0 0.7700 0.2520 0.5861" fovy="60"/>

      <!-- ============================== left arm ============================== -->
      <body name="left_shoulder_yaw_link" pos="0.75 0.52 0.3">
        <inertial pos="0 0 0" mass="3" diaginertia="0.01 0.01 0.01"/>
        <joint name="left_shoulder_yaw" class="shoulder" axis="0 0 1" range="-1.75 2.62"/>
        <geom name="left_shoulder_yaw_housing" class="visual" type="cylinder" fromto="0 0 -0.08 0 0 0.08"
              size="0.075" material="metal"/>
        <body name="left_shoulder_pitch_link">
          <inertial pos="0 0 0" mass="4" diaginertia="0.012 0.012 0.012"/>
          <joint name="left_shoulder_pitch" class="shoulder" axis="0 -1 0" range="-2.09 2.09"/>
          <geom name="left_shoulder_pitch_housing" class="visual" type="cylinder" fromto="0 -0.075 0 0 0.075 0"
                size="0.07" material="joint"/>
          <body name="left_upper_arm_link">
            <inertial pos="0.35 0 0" mass="8" diaginertia="0.017 0.18 0.18"/>
            <joint name="left_upper_arm_roll" class="upper_arm_roll" axis="1 0 0" range="-2.97 2.97"/>
            <geom name="left_upper_arm" class="visual" type="capsule" fromto="0.1 0 0 0.6 0 0" size="0.065"/>
            <!-- The upper-arm roll drive and the arm's colour band (7 DOF, WH-25: the link proportions are the
                 0.7 m upper arm and forearm of README.md). -->
            <geom name="left_upper_arm_roll_drive" class="visual" type="cylinder" fromto="0.02 0 0 0.12 0 0"
                  size="0.072" material="joint"/>
            <geom name="left_upper_arm_band" class="visual" type="cylinder" fromto="0.3 0 0 0.38 0 0" size="0.068"
                  material="band_left"/>
            <geom name="left_upper_arm_collision" class="collision_left" type="capsule" fromto="0.1 0 0 0.6 0 0"
                  size="0.065"/>
            <body name="left_elbow_link" pos="0.7 0 0">
              <inertial pos="0 0 0" mass="3" diaginertia="0.006 0.006 0.006"/>
              <joint name="left_elbow_pitch" class="elbow" axis="0 -1 0" range="-0.17 2.62"/>
              <geom name="left_elbow_housing" class="visual" type="cylinder" fromto="0 -0.07 0 0 0.07 0"
                    size="0.07" material="metal"/>
              <body name="left_forearm_link">
                <inertial pos="0.35 0 0" mass="6" diaginertia="0.009 0.13 0.13"/>
                <joint name="left_forearm_roll" class="forearm_roll" axis="1 0 0" range="-2.97 2.97"/>
                <geom name="left_forearm" class="visual" type="capsule" fromto="0.1 0 0 0.6 0 0" size="0.055"/>
                <geom name="left_forearm_roll_drive" class="visual" type="cylinder" fromto="0.02 0 0 0.11 0 0"
                      size="0.062" material="joint"/>
                <geom name="left_forearm_band" class="visual" type="cylinder" fromto="0.5 0 0 0.56 0 0" size="0.058"
                      material="band_left"/>
                <geom name="left_forearm_collision" class="collision_left" type="capsule" fromto="0.1 0 0 0.6 0 0"
                      size="0.055"/>
                <body name="left_wrist_pitch_link" pos="0.7 0 0">
                  <inertial pos="0 0 0" mass="1.5" diaginertia="0.002 0.002 0.002"/>
                  <joint name="left_wrist_pitch" class="wrist" axis="0 -1 0" range="-1.75 1.75"/>
                  <geom name="left_wrist_pitch_housing" class="visual" type="cylinder"
                        fromto="0 -0.055 0 0 0.055 0" size="0.055" material="metal"/>
                  <body name="left_wrist_yaw_link">
                    <inertial pos="0.02 0 0" mass="0.6" diaginertia="0.001 0.001 0.001"/>
                    <joint name="left_wrist_yaw" class="wrist" axis="0 0 1" range="-1.75 1.75"/>
                    <geom name="left_wrist_yaw_housing" class="visual" type="cylinder" fromto="0 0 -0.05 0 0 0.05"
                          size="0.05" material="metal"/>
                    <geom name="left_wrist_camera_housing" class="visual" type="box" pos="0.08 0 0.075"
                          size="0.03 0.022 0.022" material="dark"/>
                    <camera name="left_wrist" pos="0.111 0 0.09" xyaxes="0 -1 0 0.2490 0 0.9685" fovy="70"/>
                    <!-- The hand on its 6-axis force/torque sensor (issue 17; JL-02): a body of its own, so MuJoCo's force
                         and torque sensors at left_ft read what passes from the hand, its fingers and what it grasps (the
                         grasp weld is on this body) into the wrist. Same frame as the wrist link. -->
                    <body name="left_hand">
                      <inertial pos="0.125 0 0" mass="1.4" diaginertia="0.003 0.004 0.004"/>
                      <site name="left_ft" pos="0.06 0 0" zaxis="1 0 0" size="0.012" group="4"/>
                      <geom name="left_palm" class="visual" type="box" pos="0.12 0 0" size="0.05 0.07 0.035"
                            material="metal"/>
                      <geom name="left_palm_collision" class="collision_left" type="box" pos="0.12 0 0"
                            size="0.05 0.07 0.035"/>
                      <site name="left_tool" pos="0.27 0 0" zaxis="1 0 0" size="0.01" group="4"/>
                      <body name="left_finger">
                        <inertial pos="0.23 0.012 0" mass="0.25" diaginertia="0.0003 0.0003 0.0003"/>
                        <joint name="left_gripper" class="gripper" axis="0 1 0"/>
                        <geom name="left_finger_pad" class="visual" type="box" pos="0.23 0.012 0" size="0.06 0.01 0.018"
                              material="dark"/>
                        <geom name="left_finger_collision" class="collision_left" type="box" pos="0.23 0.012 0"
                              size="0.06 0.01 0.018"/>
                      </body>
                      <body name="left_finger_follower">
                        <inertial pos="0.23 -0.012 0" mass="0.25" diaginertia="0.0003 0.0003 0.0003"/>
                        <joint name="left_gripper_follower" class="gripper" axis="0 -1 0"/>
                        <geom name="left_finger_follower_pad" class="visual" type="box" pos="0.23 -0.012 0"
                              size="0.06 0.01 0.018" material="dark"/>
                        <geom name="left_finger_follower_collision" class="collision_left" type="box"
                              pos="0.23 -0.012 0" size="0.06 0.01 0.018"/>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>

      <!-- ============================== right arm (mirror of the left) ============================== -->
      <body name="right_shoulder_yaw_link" pos="0.75 -0.52 0.3">
        <inertial pos="0 0 0" mass="3" diaginertia="0.01 0.01 0.01"/>
        <joint name="right_shoulder_yaw" class="shoulder" axis="0 0 -1" range="-1.75 2.62"/>
        <geom name="right_shoulder_yaw_housing" class="visual" type="cylinder" fromto="0 0 -0.08 0 0 0.08"
              size="0.075" material="metal"/>
        <body name="right_shoulder_pitch_link">
          <inertial pos="0 0 0" mass="4" diaginertia="0.012 0.012 0.012"/>
          <joint name="right_shoulder_pitch" class="shoulder" axis="0 -1 0" range="-2.09 2.09"/>
          <geom name="right_shoulder_pitch_housing" class="visual" type="cylinder"
                fromto="0 -0.075 0 0 0.075 0" size="0.07" material="joint"/>
          <body name="right_upper_arm_link">
            <inertial pos="0.35 0 0" mass="8" diaginertia="0.017 0.18 0.18"/>
            <joint name="right_upper_arm_roll" class="upper_arm_roll" axis="-1 0 0" range="-2.97 2.97"/>
            <geom name="right_upper_arm" class="visual" type="capsule" fromto="0.1 0 0 0.6 0 0" size="0.065"/>
            <!-- The upper-arm roll drive and the arm's colour band (7 DOF, WH-25: the link proportions are the
                 0.7 m upper arm and forearm of README.md). -->
            <geom name="right_upper_arm_roll_drive" class="visual" type="cylinder" fromto="0.02 0 0 0.12 0 0"
                  size="0.072" material="joint"/>
            <geom name="right_upper_arm_band" class="visual" type="cylinder" fromto="0.3 0 0 0.38 0 0" size="0.068"
                  material="band_right"/>
            <geom name="right_upper_arm_collision" class="collision_right" type="capsule"
                  fromto="0.1 0 0 0.6 0 0" size="0.065"/>
            <body name="right_elbow_link" pos="0.7 0 0">
              <inertial pos="0 0 0" mass="3" diaginertia="0.006 0.006 0.006"/>
              <joint name="right_elbow_pitch" class="elbow" axis="0 -1 0" range="-0.17 2.62"/>
              <geom name="right_elbow_housing" class="visual" type="cylinder" fromto="0 -0.07 0 0 0.07 0"
                    size="0.07" material="metal"/>
              <body name="right_forearm_link">
                <inertial pos="0.35 0 0" mass="6" diaginertia="0.009 0.13 0.13"/>
                <joint name="right_forearm_roll" class="forearm_roll" axis="-1 0 0" range="-2.97 2.97"/>
                <geom name="right_forearm" class="visual" type="capsule" fromto="0.1 0 0 0.6 0 0" size="0.055"/>
                <geom name="right_forearm_roll_drive" class="visual" type="cylinder" fromto="0.02 0 0 0.11 0 0"
                      size="0.062" material="joint"/>
                <geom name="right_forearm_band" class="visual" type="cylinder" fromto="0.5 0 0 0.56 0 0" size="0.058"
                      material="band_right"/>
                <geom name="right_forearm_collision" class="collision_right" type="capsule"
                      fromto="0.1 0 0 0.6 0 0" size="0.055"/>
                <body name="right_wrist_pitch_link" pos="0.7 0 0">
                  <inertial pos="0 0 0" mass="1.5" diaginertia="0.002 0.002 0.002"/>
                  <joint name="right_wrist_pitch" class="wrist" axis="0 -1 0" range="-1.75 1.75"/>
                  <geom name="right_wrist_pitch_housing" class="visual" type="cylinder"
                        fromto="0 -0.055 0 0 0.055 0" size="0.055" material="metal"/>
                  <body name="right_wrist_yaw_link">
                    <inertial pos="0.02 0 0" mass="0.6" diaginertia="0.001 0.001 0.001"/>
                    <joint name="right_wrist_yaw" class="wrist" axis="0 0 -1" range="-1.75 1.75"/>
                    <geom name="right_wrist_yaw_housing" class="visual" type="cylinder"
                          fromto="0 0 -0.05 0 0 0.05" size="0.05" material="metal"/>
                    <geom name="right_wrist_camera_housing" class="visual" type="box" pos="0.08 0 0.075"
                          size="0.03 0.022 0.022" material="dark"/>
                    <camera name="right_wrist" pos="0.111 0 0.09" xyaxes="0 -1 0 0.2490 0 0.9685" fovy="70"/>
                    <!-- The hand on its 6-axis force/torque sensor (issue 17; JL-02): a body of its own, so MuJoCo's force
                         and torque sensors at right_ft read what passes from the hand, its fingers and what it grasps (the
                         grasp weld is on this body) into the wrist. Same frame as the wrist link. -->
                    <body name="right_hand">
                      <inertial pos="0.125 0 0" mass="1.4" diaginertia="0.003 0.004 0.004"/>
                      <site name="right_ft" pos="0.06 0 0" zaxis="1 0 0" size="0.012" group="4"/>
                      <geom name="right_palm" class="visual" type="box" pos="0.12 0 0" size="0.05 0.07 0.035"
                            material="metal"/>
                      <geom name="right_palm_collision" class="collision_right" type="box" pos="0.12 0 0"
                            size="0.05 0.07 0.035"/>
                      <site name="right_tool" pos="0.27 0 0" zaxis="1 0 0" size="0.01" group="4"/>
                      <body name="right_finger">
                        <inertial pos="0.23 -0.012 0" mass="0.25" diaginertia="0.0003 0.0003 0.0003"/>
                        <joint name="right_gripper" class="gripper" axis="0 -1 0"/>
                        <geom name="right_finger_pad" class="visual" type="box" pos="0.23 -0.012 0"
                              size="0.06 0.01 0.018" material="dark"/>
                        <geom name="right_finger_collision" class="collision_right" type="box" pos="0.23 -0.012 0"
                              size="0.06 0.01 0.018"/>
                      </body>
                      <body name="right_finger_follower">
                        <inertial pos="0.23 0.012 0" mass="0.25" diaginertia="0.0003 0.0003 0.0003"/>
                        <joint name="right_gripper_follower" class="gripper" axis="0 1 0"/>
                        <geom name="right_finger_follower_pad" class="visual" type="box" pos="0.23 0.012 0"
                              size="0.06 0.01 0.018" material="dark"/>
                        <geom name="right_finger_follower_collision" class="collision_right" type="box"
                              pos="0.23 0.012 0" size="0.06 0.01 0.018"/>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>

      <!-- ============================== head ============================== -->
      <body name="head_pan_link" pos="0.8 0 0.5">
        <inertial pos="0 0 0.06" mass="3" diaginertia="0.01 0.01 0.01"/>
        <joint name="head_pan" class="head" axis="0 0 1" range="-2.97 2.97"/>
        <geom name="neck" class="visual" type="cylinder" fromto="0 0 0 0 0 0.13" size="0.06" material="joint"/>
        <body name="head_link" pos="0 0 0.2">
          <inertial pos="0.02 0 0" mass="8" diaginertia="0.06 0.05 0.06"/>
          <joint name="head_tilt" class="head" axis="0 1 0" range="-0.79 1.57"/>
          <geom name="head_box" class="visual" type="box" pos="0.02 0 0" size="0.1 0.15 0.08"/>
          <!-- The stereo head's twin cameras (WH-18: the head camera; the seed's stereo pair on the pan/tilt neck):
               a camera body each side of the head, lens forward. The image is camera fts_head's, between them. -->
          <geom name="head_camera_left" class="visual" type="box" pos="0.03 0.19 0.0" size="0.1 0.04 0.045"
                material="dark"/>
          <geom name="head_camera_right" class="visual" type="box" pos="0.03 -0.19 0.0" size="0.1 0.04 0.045"
                material="dark"/>
          <geom name="head_camera_left_lens" class="visual" type="cylinder" fromto="0.13 0.19 0 0.17 0.19 0"
                size="0.03" material="lens"/>
          <geom name="head_camera_right_lens" class="visual" type="cylinder" fromto="0.13 -0.19 0 0.17 -0.19 0"
                size="0.03" material="lens"/>
          <geom name="head_lens_left" class="visual" type="cylinder" fromto="0.12 0.06 0 0.135 0.06 0"
                size="0.03" material="lens"/>
          <geom name="head_lens_right" class="visual" type="cylinder" fromto="0.12 -0.06 0 0.135 -0.06 0"
                size="0.03" material="lens"/>
          <geom name="head_collision" class="collision" type="box" pos="0.02 0 0" size="0.1 0.15 0.08"/>
          <camera name="head" pos="0.14 0 0" xyaxes="0 -1 0 0 0 1" fovy="50"/>
        </body>
      </body>
    </body>
  </worldbody>

  <equality>
    <joint name="left_gripper_coupling" joint1="left_gripper_follower" joint2="left_gripper"
           polycoef="0 1 0 0 0"/>
    <joint name="right_gripper_coupling" joint1="right_gripper_follower" joint2="right_gripper"
           polycoef="0 1 0 0 0"/>
  </equality>

  <sensor>
    <!-- The wrist force/torque sensors (issue 17): site frame, the force and torque the hand passes to the wrist.
         server/sim/force.py filters, tares and turns them into the tool frame. -->
    <force name="left_ft_force" site="left_ft"/>
    <torque name="left_ft_torque" site="left_ft"/>
    <force name="right_ft_force" site="right_ft"/>
    <torque name="right_ft_torque" site="right_ft"/>
  </sensor>

  <actuator>
    <position name="left_shoulder_yaw" class="shoulder" joint="left_shoulder_yaw"/>
    <position name="left_shoulder_pitch" class="shoulder" joint="left_shoulder_pitch"/>
    <position name="left_upper_arm_roll" class="upper_arm_roll" joint="left_upper_arm_roll"/>
    <position name="left_elbow_pitch" class="elbow" joint="left_elbow_pitch"/>
    <position name="left_forearm_roll" class="forearm_roll" joint="left_forearm_roll"/>
    <position name="left_wrist_pitch" class="wrist" joint="left_wrist_pitch"/>
    <position name="left_wrist_yaw" class="wrist" joint="left_wrist_yaw"/>
    <position name="left_gripper" class="gripper" joint="left_gripper"/>
    <position name="right_shoulder_yaw" class="shoulder" joint="right_shoulder_yaw"/>
    <position name="right_shoulder_pitch" class="shoulder" joint="right_shoulder_pitch"/>
    <position name="right_upper_arm_roll" class="upper_arm_roll" joint="right_upper_arm_roll"/>
    <position name="right_elbow_pitch" class="elbow" joint="right_elbow_pitch"/>
    <position name="right_forearm_roll" class="forearm_roll" joint="right_forearm_roll"/>
    <position name="right_wrist_pitch" class="wrist" joint="right_wrist_pitch"/>
    <position name="right_wrist_yaw" class="wrist" joint="right_wrist_yaw"/>
    <position name="right_gripper" class="gripper" joint="right_gripper"/>
    <position name="head_pan" class="head" joint="head_pan"/>
    <position name="head_tilt" class="head" joint="head_tilt"/>
  </actuator>
</mujoco>
