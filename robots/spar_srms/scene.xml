<mujoco model="spar_srms scene">
  <!-- The RMS alone on a stand, for viewing and testing. The composed Orbiter scene is
       ../orbiter_payload_bay/scene.xml (load it with robots.load_scene_model()). -->

  <!-- Zero g: the RMS is too weak to move itself under 1 g (TR-10, L7581). -->
  <option gravity="0 0 0" timestep="0.002" integrator="implicitfast"/>

  <statistic center="-6.5 0 1.5" extent="16"/>

  <visual>
    <quality shadowsize="0" offsamples="0"/>
    <global offwidth="640" offheight="480" azimuth="120" elevation="-25"/>
    <headlight ambient="0.3 0.3 0.3" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
    <map znear="0.001" zfar="10"/>
  </visual>

  <asset>
    <!-- Attached below with prefix "rms_", which gives the exact names (see srms.xml). -->
    <model name="srms" file="srms.xml"/>
    <texture name="skybox" type="skybox" builtin="gradient" rgb1="0.10 0.13 0.22" rgb2="0 0 0" width="64"
             height="64"/>
    <material name="stand" rgba="0.35 0.36 0.38 1"/>
  </asset>

  <worldbody>
    <light name="sun" directional="true" castshadow="false" pos="0 0 10" dir="0.3 -0.2 -1"
           diffuse="0.6 0.6 0.6" specular="0.1 0.1 0.1"/>
    <attach model="srms" body="base" prefix="rms_"/>
    <!-- A stand standing in for the port sill longeron; visual only. -->
    <geom name="stand_longeron" type="box" pos="-7.6 0.225 -0.125" size="7.9 0.125 0.125" material="stand"
          contype="0" conaffinity="0" group="2"/>
  </worldbody>

  <keyframe>
    <!-- qpos in kinematic order: shoulder yaw, shoulder pitch, the upper boom's five flex coordinates, elbow
         pitch, the lower boom's five, wrist pitch, yaw, roll, the end-effector interface's three (srms.xml).
         Flex coordinates are zero (undeflected) in every keyframe. -->
    <!-- Stowed: straight aft along the longeron, every joint at zero. -->
    <key name="home" qpos="0 0  0 0 0 0 0  0  0 0 0 0 0  0 0 0  0 0 0" ctrl="0 0 0 0 0 0"/>
    <!-- A representative "elbow up" pose (negative elbow pitch). -->
    <key name="elbow_up" qpos="0.3 0.6  0 0 0 0 0  -1.2  0 0 0 0 0  0.6 -0.3 0  0 0 0"
         ctrl="0 0 0 0 0 0"/>
  </keyframe>
</mujoco>
