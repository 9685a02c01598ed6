<mujoco model="nasa_fts scene">
  <!-- The FTS alone, its grapple fixture held fixed at the origin (as if by a rigid RMS end effector), for
       viewing and testing. The composed Orbiter scene is ../orbiter_payload_bay/scene.xml (load it with
       robots.load_scene_model()); it takes the FTS part of its "home" keyframe from this file's "home". -->

  <option gravity="0 0 0" timestep="0.002" integrator="implicitfast"/>

  <statistic center="1.2 0 0" extent="3"/>

  <visual>
    <quality shadowsize="0" offsamples="0"/>
    <global offwidth="640" offheight="480" azimuth="150" elevation="-20"/>
    <headlight ambient="0.3 0.3 0.3" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
    <map znear="0.005" zfar="30"/>
  </visual>

  <asset>
    <!-- Attached below with prefix "fts_", which gives the exact names (see fts.xml). -->
    <model name="fts" file="fts.xml"/>
    <texture name="skybox" type="skybox" builtin="gradient" rgb1="0.10 0.13 0.22" rgb2="0 0 0" width="64"
             height="64"/>
    <material name="ee_stub" rgba="0.80 0.80 0.78 1"/>
  </asset>

  <worldbody>
    <light name="sun" directional="true" castshadow="false" pos="0 0 5" dir="0.3 -0.2 -1"
           diffuse="0.6 0.6 0.6" specular="0.1 0.1 0.1"/>
    <attach model="fts" body="base" prefix="fts_"/>
    <!-- A stub of the RMS snare end effector holding the grapple fixture; visual only. -->
    <geom name="rms_end_effector_stub" type="cylinder" fromto="-0.7 0 0 0 0 0" size="0.17" material="ee_stub"
          contype="0" conaffinity="0" group="2"/>
  </worldbody>

  <keyframe>
    <!-- Relaxed: upper arms forward-down, forearms level, grippers half open, head tilted down at the work
         area. Order per arm: shoulder_yaw shoulder_pitch upper_arm_roll elbow_pitch forearm_roll
         wrist_pitch wrist_yaw gripper gripper_follower; then head_pan head_tilt.
         ctrl has no follower entries (the follower is not actuated). -->
    <key name="home"
         qpos="0.2 -1.0 0 1.2 0 -0.8 0 0.02 0.02
               0.2 -1.0 0 1.2 0 -0.8 0 0.02 0.02
               0 0.75"
         ctrl="0.2 -1.0 0 1.2 0 -0.8 0 0.02
               0.2 -1.0 0 1.2 0 -0.8 0 0.02
               0 0.75"/>
    <!-- Everything at zero: arms straight forward, grippers closed. -->
    <key name="zero"/>
  </keyframe>
</mujoco>
