<mujoco model="spar_srms">
  <!--
    Shuttle Remote Manipulator System (SPAR Aerospace "Canadarm"), the arm alone: base (MPM shoulder
    pedestal) to the snare end effector. Primitives only. Sources for every number: README.md.

    Frame: the file's origin is the top of the port sill longeron under the shoulder (the MPM shoulder
    pedestal). At qpos = 0 the arm is stowed straight along -x (aft), booms 0.3 m above the origin, and
    every body frame is aligned with the world frame.
      rms_shoulder_yaw    about +z              positive swings the arm toward -y (starboard)
      rms_shoulder_pitch  about +y              positive lifts the arm up out of the bay (+z)
      rms_elbow_pitch     about +y              negative folds the lower boom down: "elbow up" is negative
      rms_wrist_pitch     about +y              positive lifts the end effector
      rms_wrist_yaw       about +z (of its link)
      rms_wrist_roll      about -x (the boom / end-effector axis, pointing out of the end effector)
    Six in-line joints in this order, 50 ft overall: TR-02 (L7513), ES-02 (L7418).
    Joint 3.05 rad travel and the other limits are public approximate figures (README), TR-02 says only
    "all joints except wrist roll under +-180 deg".

    Site rms_end_effector: at the snare end-effector tip, z out along the end-effector axis, x "up" (the
    wrist-camera side) at qpos = 0. Body rms_ee_attach: the grapple interface a payload mounts to, same
    point, x out along the end-effector axis, z up; a payload's own frame attaches with identity pose.
    Cameras (TR-04, L7535): rms_elbow (pan/tilt unit on the lower boom; pan/tilt/zoom slewed by the server) and
    rms_wrist (fixed, looking along the end-effector axis; the grapple target pin lines up with it, TR-02).

    Flexibility (README "Boom flexibility"): each long boom is three segments (upper_arm, upper_arm_2, upper_arm_3;
    lower_arm, lower_arm_2, lower_arm_3) on passive hinges rms_<boom>_flex1_bend_y/_bend_z/_twist and
    rms_<boom>_flex2_bend_y/_bend_z, and the end effector (end_effector_link) sits on rms_ee_flex_bend_y/_bend_z/
    _twist at the wrist-roll flange. Their stiffness and damping are in control.toml [flex]; robots.load_* apply
    them, or delete the joints when [flex] enabled = false (each boom then welds into one rigid body).

    Names: elements here are named WITHOUT the "rms_" stem ("shoulder_yaw", "end_effector", "ee_attach",
    "elbow", ...). Every scene attaches this file with <attach model=... body="base" prefix="rms_"/>, which
    gives the exact names used everywhere else (rms_shoulder_yaw, rms_end_effector, rms_elbow, ...) and
    keeps this model's default classes apart from the other models' (rms_visual, rms_collision, ...).
    The comments in this file use the full, prefixed names.

    No keyframe here on purpose: keyframes are per scene (scene.xml), and a keyframe in an attached
    model would clash with the composed scene's "home".
  -->
  <compiler angle="radian" autolimits="true"/>

  <default>
    <default class="arm">
      <joint type="hinge" damping="0" frictionloss="0"/>
      <default class="visual">
        <geom type="cylinder" contype="0" conaffinity="0" group="2" density="0" material="blanket"/>
      </default>
      <!-- Collision bits (shared convention, robots/README.md): 1 bay, 2 RMS, 4 FTS body, 8 FTS left arm,
           16 FTS right arm, 32 ORUs. The RMS collides with everything but itself. -->
      <default class="collision">
        <geom type="capsule" group="3" contype="2" conaffinity="61" density="0"/>
      </default>
      <!-- Servo classes: rate loops with tachometer feedback (JL-10 L3407, TR-06 L7551), MuJoCo <velocity>
           actuators: torque = kv (commanded rate - joint rate), within forcerange. The sim's 80 ms servo cycle
           (SS-06) writes the commanded rate, with its position-hold loop on the joint encoder (server/sim/servo.py;
           README.md, "Joint servos"). kv/forcerange must equal control.toml, ctrlrange its rate_limit x 1.5
           (server/sim/config.py RATE_COMMAND_LIMIT; tests/test_robots/test_layout.py).
           armature: motor inertia reflected through the ~1800:1 joint gearboxes (assumption). Torque limits
           are assumptions (TR-10: the arm cannot lift itself in 1 g, i.e. well under ~3e4 N m at the shoulder). -->
      <default class="shoulder">
        <joint armature="5000"/>
        <velocity kv="1.0e6" forcerange="-4500 4500" ctrlrange="-0.06 0.06"/>
      </default>
      <default class="elbow">
        <joint armature="3000"/>
        <velocity kv="4.5e5" forcerange="-3300 3300" ctrlrange="-0.102 0.102"/>
      </default>
      <default class="wrist">
        <joint armature="500"/>
        <velocity kv="5.0e4" forcerange="-1800 1800" ctrlrange="-0.18 0.18"/>
      </default>
      <!-- Passive flex hinges of the booms and the end-effector interface: unlimited, no armature, no
           actuator. stiffness and damping are set at load from control.toml [flex] (robots/__init__.py),
           so the maintainer tunes them there; loaded without robots.*, this file's flex joints are free. -->
      <default class="flex">
        <joint stiffness="0" damping="0"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="blanket" rgba="0.93 0.93 0.90 1"/>
    <material name="hardware" rgba="0.62 0.63 0.66 1"/>
    <material name="dark" rgba="0.12 0.12 0.13 1"/>
    <material name="ee" rgba="0.80 0.80 0.78 1"/>
    <material name="stripe" rgba="0.15 0.15 0.15 1"/>
    <!-- Issue 20's recognisable visuals: the joint housings a darker grey than the white booms, black bands at the
         boom ends (as on the flight arm), the snare end effector's dark opening. Visual geoms only. -->
    <material name="joint" rgba="0.42 0.43 0.47 1" specular="0.4"/>
  </asset>

  <worldbody>
    <body name="base" childclass="arm">
      <!-- MPM shoulder pedestal on the longeron and the shoulder brace (TR-02: bolted to the longeron). -->
      <geom name="mpm_pedestal" class="visual" type="box" pos="0 0.05 0.05" size="0.3 0.3 0.05"
            material="hardware"/>
      <geom name="shoulder_brace" class="visual" pos="0 0 0.14" size="0.24 0.04" material="hardware"/>

      <body name="shoulder_yaw_link" pos="0 0 0.3">
        <inertial pos="0 0 -0.06" mass="40" diaginertia="1.5 1.5 1.2"/>
        <joint name="shoulder_yaw" class="shoulder" axis="0 0 1" range="-3.05 3.05"/>
        <geom name="shoulder_yaw_housing" class="visual" pos="0 0 -0.06" size="0.22 0.06"
              material="joint"/>

        <!-- Each long boom is three rigid segments of equal length and a third of its mass, joined by
             passive hinges (SS-04: bending in two perpendicular planes and torsion in each long boom, here as
             lumped springs): after the first segment rms_<boom>_flex1_bend_y, _bend_z and _twist, after the
             second rms_<boom>_flex2_bend_y and _bend_z, so five flex coordinates per boom, as the DRS's five
             modes. Stiffness and damping of every flex joint come from control.toml [flex] (robots.load_*
             apply them; this file alone has none). Geoms, cameras and sites sit on the segment they are on. -->
        <body name="upper_arm">
          <inertial pos="-1.0666666667 0 0" mass="43.3333333333" diaginertia="1.6666666667 16.4345679 16.4345679"/>
          <joint name="shoulder_pitch" class="shoulder" axis="0 1 0" range="-0.0349 2.5307"/>
          <geom name="shoulder_pitch_housing" class="visual" fromto="0 -0.2 0 0 0.2 0" size="0.22"
                material="joint"/>
          <geom name="upper_boom" class="visual" fromto="-0.22 0 0 -2.1333333333 0 0" size="0.19"/>
          <geom name="upper_boom_band_shoulder" class="visual" fromto="-0.3 0 0 -0.5 0 0" size="0.195" material="stripe"/>
          <geom name="upper_boom_collision" class="collision" fromto="-0.45 0 0 -2.1333333333 0 0" size="0.19"/>

          <body name="upper_arm_2" pos="-2.1333333333 0 0">
            <inertial pos="-1.0666666667 0 0" mass="43.3333333333" diaginertia="1.6666666667 16.4345679 16.4345679"/>
            <joint name="upper_flex1_bend_y" class="flex" axis="0 1 0"/>
            <joint name="upper_flex1_bend_z" class="flex" axis="0 0 1"/>
            <joint name="upper_flex1_twist" class="flex" axis="1 0 0"/>
            <geom name="upper_boom_2" class="visual" fromto="0 0 0 -2.1333333333 0 0" size="0.19"/>
            <geom name="upper_boom_2_collision" class="collision" fromto="0 0 0 -2.1333333333 0 0" size="0.19"/>

            <body name="upper_arm_3" pos="-2.1333333333 0 0">
              <inertial pos="-1.0666666667 0 0" mass="43.3333333333"
                        diaginertia="1.6666666667 16.4345679 16.4345679"/>
              <joint name="upper_flex2_bend_y" class="flex" axis="0 1 0"/>
              <joint name="upper_flex2_bend_z" class="flex" axis="0 0 1"/>
              <geom name="upper_boom_3" class="visual" fromto="0 0 0 -1.9333333333 0 0" size="0.19"/>
              <geom name="upper_boom_band_elbow" class="visual" fromto="-1.6 0 0 -1.8 0 0" size="0.195" material="stripe"/>
              <geom name="elbow_housing" class="visual" fromto="-2.1333333333 -0.2 0 -2.1333333333 0.2 0"
                    size="0.21" material="joint"/>
              <geom name="upper_boom_3_collision" class="collision" fromto="0 0 0 -1.8833333333 0 0" size="0.19"/>

              <body name="lower_arm" pos="-2.1333333334 0 0">
                <inertial pos="-1.1833333333 0 0" mass="46.6666666667"
                          diaginertia="1.6666666667 21.7820988 21.7820988"/>
                <joint name="elbow_pitch" class="elbow" axis="0 1 0" range="-2.7925 0.0349"/>
                <geom name="lower_boom" class="visual" fromto="-0.21 0 0 -2.3666666667 0 0" size="0.19"/>
                <!-- Elbow CCTV on its pan/tilt unit (TR-04): home pointing down the lower boom; the server slews it. -->
                <geom name="elbow_camera_mount" class="visual" type="box" pos="-0.7 0 0.24" size="0.05 0.05 0.06"
                      material="hardware"/>
                <geom name="elbow_camera_housing" class="visual" type="box" pos="-0.7 0 0.36"
                      size="0.14 0.08 0.07" material="dark"/>
                <camera name="elbow" pos="-0.85 0 0.36" xyaxes="0 1 0 -0.052 0 0.9986" fovy="40"/>
                <geom name="lower_boom_collision" class="collision" fromto="-0.45 0 0 -2.3666666667 0 0"
                      size="0.19"/>

                <body name="lower_arm_2" pos="-2.3666666667 0 0">
                  <inertial pos="-1.1833333333 0 0" mass="46.6666666667"
                            diaginertia="1.6666666667 21.7820988 21.7820988"/>
                  <joint name="lower_flex1_bend_y" class="flex" axis="0 1 0"/>
                  <joint name="lower_flex1_bend_z" class="flex" axis="0 0 1"/>
                  <joint name="lower_flex1_twist" class="flex" axis="1 0 0"/>
                  <geom name="lower_boom_2" class="visual" fromto="0 0 0 -2.3666666667 0 0" size="0.19"/>
                  <geom name="lower_boom_band" class="visual" fromto="-1.0333333333 0 0 -1.3333333333 0 0"
                        size="0.195" material="stripe"/>
                  <geom name="lower_boom_2_collision" class="collision" fromto="0 0 0 -2.3666666667 0 0"
                        size="0.19"/>

                  <body name="lower_arm_3" pos="-2.3666666667 0 0">
                    <inertial pos="-1.1833333333 0 0" mass="46.6666666667"
                              diaginertia="1.6666666667 21.7820988 21.7820988"/>
                    <joint name="lower_flex2_bend_y" class="flex" axis="0 1 0"/>
                    <joint name="lower_flex2_bend_z" class="flex" axis="0 0 1"/>
                    <geom name="lower_boom_3" class="visual" fromto="0 0 0 -2.1666666667 0 0" size="0.19"/>
                    <geom name="lower_boom_band_wrist" class="visual" fromto="-1.8 0 0 -2.0 0 0" size="0.195"
                          material="stripe"/>
                    <geom name="lower_boom_3_collision" class="collision" fromto="0 0 0 -1.9666666667 0 0"
                          size="0.19"/>

                    <body name="wrist_pitch_link" pos="-2.3666666666 0 0">
                      <inertial pos="-0.12 0 0" mass="25" diaginertia="0.45 0.5 0.5"/>
                      <joint name="wrist_pitch" class="wrist" axis="0 1 0" range="-2.0944 2.0944"/>
                      <geom name="wrist_pitch_housing" class="visual" fromto="0 -0.19 0 0 0.19 0" size="0.19"
                            material="joint"/>
                      <geom name="wrist_pitch_yoke" class="visual" type="box" pos="-0.2 0 0"
                            size="0.08 0.14 0.14" material="hardware"/>

                      <body name="wrist_yaw_link" pos="-0.35 0 0">
                        <inertial pos="-0.05 0 0" mass="25" diaginertia="0.5 0.5 0.45"/>
                        <joint name="wrist_yaw" class="wrist" axis="0 0 1" range="-2.0944 2.0944"/>
                        <geom name="wrist_yaw_housing" class="visual" fromto="0 0 -0.18 0 0 0.18" size="0.18"
                              material="joint"/>
                        <geom name="wrist_collision" class="collision" fromto="0.35 0 0 0 0 0" size="0.18"/>

                        <body name="wrist_roll_link" pos="-0.35 0 0">
                          <inertial pos="-0.15 0 0" mass="12" diaginertia="0.25 0.15 0.15"/>
                          <joint name="wrist_roll" class="wrist" axis="-1 0 0" range="-7.8 7.8"/>
                          <geom name="wrist_roll_housing" class="visual" fromto="-0.17 0 0 -0.3 0 0" size="0.19"
                                material="joint"/>

                          <!-- Standard snare end effector (TR-02: snares an 11 in grapple pin), on the
                               end-effector / grapple interface compliance: three passive hinges at the
                               wrist-roll flange (rms_ee_flex_bend_y, _bend_z, _twist; control.toml [flex]).
                               The compliance of the snare, the rigidized grapple fixture and the flange is
                               lumped there, so the unloaded arm keeps a real mass on it (assumption). -->
                          <body name="end_effector_link" pos="-0.3 0 0">
                            <inertial pos="-0.41 0 0" mass="38" diaginertia="0.55 1.0 1.0"/>
                            <joint name="ee_flex_bend_y" class="flex" axis="0 1 0"/>
                            <joint name="ee_flex_bend_z" class="flex" axis="0 0 1"/>
                            <joint name="ee_flex_twist" class="flex" axis="1 0 0"/>
                            <geom name="end_effector_shell" class="visual" fromto="0 0 0 -0.67 0 0" size="0.17"
                                  material="ee"/>
                            <geom name="end_effector_ring" class="visual" fromto="-0.67 0 0 -0.7 0 0" size="0.18"
                                  material="dark"/>
                            <!-- The snare's three wires close inside this opening on the grapple pin (TR-02). -->
                            <geom name="end_effector_opening" class="visual" fromto="-0.69 0 0 -0.705 0 0" size="0.13"
                                  material="stripe"/>
                            <!-- Wrist CCTV, fixed, boresighted along the end-effector axis (TR-04). -->
                            <geom name="wrist_camera_housing" class="visual" type="box" pos="-0.15 0 0.26"
                                  size="0.13 0.07 0.07" material="dark"/>
                            <camera name="wrist" pos="-0.29 0 0.26" xyaxes="0 1 0 0 0 1" fovy="50"/>
                            <geom name="end_effector_collision" class="collision" fromto="0.1 0 0 -0.53 0 0"
                                  size="0.17"/>
                            <site name="end_effector" pos="-0.7 0 0" zaxis="-1 0 0" size="0.03" group="4"/>
                            <!-- The tip accelerometer (rms_tip_accel) of the resonance tool, at the tip. -->
                            <site name="tip_accel" pos="-0.7 0 0" size="0.02" group="4"/>
                            <body name="ee_attach" pos="-0.7 0 0" quat="0 0 0 1">
                              <!-- The end-effector force/torque sensor (issue 17; DM-01: the DEE began as an F/T
                                   sensor for the RMS): what the payload on ee_attach passes into the snare. -->
                              <site name="ft" pos="0 0 0" zaxis="1 0 0" size="0.03" group="4"/>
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
      </body>
    </body>
  </worldbody>

  <actuator>
    <velocity name="shoulder_yaw" class="shoulder" joint="shoulder_yaw"/>
    <velocity name="shoulder_pitch" class="shoulder" joint="shoulder_pitch"/>
    <velocity name="elbow_pitch" class="elbow" joint="elbow_pitch"/>
    <velocity name="wrist_pitch" class="wrist" joint="wrist_pitch"/>
    <velocity name="wrist_yaw" class="wrist" joint="wrist_yaw"/>
    <velocity name="wrist_roll" class="wrist" joint="wrist_roll"/>
  </actuator>

  <sensor>
    <!-- Tip acceleration for the resonance tool (issue 15, item 5): site frame, linear, m/s^2. -->
    <accelerometer name="tip_accel" site="tip_accel"/>
    <!-- The end-effector force/torque sensor (issue 17): site frame; server/sim/force.py takes it on. -->
    <force name="ft_force" site="ft"/>
    <torque name="ft_torque" site="ft"/>
  </sensor>
</mujoco>
