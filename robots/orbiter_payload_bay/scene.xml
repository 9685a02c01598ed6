<mujoco model="orbiter_payload_bay scene">
  <!--
    THE COMPOSED SCENE: the payload bay (payload_bay.xml) + the Shuttle RMS on the port sill longeron
    (../spar_srms/srms.xml) + the FTS on the RMS end effector (../nasa_fts/fts.xml) + the worksite.
    The robot files are reused, never copied.

    How it is composed (robots/README.md, "Composition"):
      1. The RMS is attached here, in MJCF, with <attach prefix="rms_">. srms.xml names its elements
         without that stem, so the result is the exact names (rms_shoulder_yaw, rms_end_effector, ...).
      2. MJCF cannot attach a model inside a body that itself came from another attached model, so the
         FTS is attached by robots.load_scene_spec() with MjSpec: the custom text "attach:nasa_fts" below
         names the file, its root body, the RMS body it goes in (rms_ee_attach) and the prefix (fts_).
      3. The "home" keyframe below holds the ORUs and the RMS; load_scene_spec() fills in the FTS joints
         from the "home" keyframe of ../nasa_fts/scene.xml (the FTS standalone scene is fixed-base, so its
         qpos is exactly the FTS joints).
    So: load THE scene with robots.load_scene_model() (or robots.load_scene_spec() to edit it first).
    MjModel.from_xml_path() on this file also works but gives the bay and the RMS without the FTS.
  -->
  <include file="payload_bay.xml"/>

  <asset>
    <model name="srms" file="../spar_srms/srms.xml"/>
  </asset>

  <worldbody>
    <!-- RMS shoulder on the port sill longeron near the forward bulkhead (TR-02, L7513; ES-02, L7424).
         rms_base is on the longeron top; the shoulder joints are 0.3 m above it, at (-0.7, 2.2, 0.3). -->
    <body name="rms_mount" pos="-0.7 2.2 0">
      <attach model="srms" body="base" prefix="rms_"/>
    </body>
  </worldbody>

  <custom>
    <text name="attach:nasa_fts"
          data="file=../nasa_fts/fts.xml body=base parent=rms_ee_attach prefix=fts_ keyframes=../nasa_fts/scene.xml"/>
    <!-- Grasp welds (robots.load_scene_spec adds them, inactive): one weld equality per hand and object,
         named grasp/<hand>/<object>. The robot side activates one at its current relative pose when a
         closed gripper holds the object's handle (server/sim/grasp.py): an explicit, documented grasp
         constraint instead of friction alone (issue 7). -->
    <text name="grasp:fts"
          data="hands=fts_left_hand,fts_right_hand objects=oru,oru_spare"/>
    <!-- Receptacle latches: one inactive weld per latch site and object, named latch/<site>/<object>,
         between the site's body and the object. An ORU released (or starting) seated within the capture
         range of a latch site is latched there; grasping it unlatches it (server/sim/grasp.py). -->
    <text name="latch:worksite" data="sites=receptacle_target,stow_target objects=oru,oru_spare"/>
  </custom>

  <keyframe>
    <!-- FTS held above the worksite, facing aft, tools about 0.5 m above the ORU handles; RMS elbow up, clear
         of both longerons. qpos: oru (7), oru_spare (7), then the RMS in kinematic order (shoulder yaw and
         pitch, the upper boom's 5 flex coordinates, elbow pitch, the lower boom's 5, wrist pitch, yaw and
         roll, the end-effector interface's 3: ../spar_srms/scene.xml), flex at zero; the FTS joints are
         appended by robots.load_scene_spec(). ctrl: the six RMS actuators. -->
    <key name="home"
         qpos="-10 0.3 -0.579 1 0 0 0
               -10 -0.3 -0.579 1 0 0 0
               0.3542 1.2596  0 0 0 0 0  -2.2261  0 0 0 0 0  0.9665 -0.3542 0  0 0 0"
         ctrl="0.3542 1.2596 -2.2261 0.9665 -0.3542 0"/>
  </keyframe>
</mujoco>
