<mujoco model="orbiter_payload_bay">
  <!--
    Space Shuttle Orbiter payload bay, doors open, with the bay CCTV cameras, floodlights and an FTS
    worksite (task panel, ORU receptacle, stowage slot, two free ORUs). Primitives only. Sources for every
    number: README.md.

    World frame (robots/README.md): x forward (toward the nose / crew cabin), y to port, z up out of the
    open bay. Origin on the bay centreline at the forward bulkhead (the crew-cabin aft bulkhead with the
    two aft flight-deck windows), at the height of the sill longerons (longeron tops at z = 0).
    The bay runs from x = 0 to x = -18.3 m and is 4.6 m wide (public NASA Shuttle reference data:
    payload bay 60 ft x 15 ft); its floor is a half-cylinder of radius 2.3 m below z = 0.

    This file is the bay alone (it loads and steps on its own). The composed scene, with the RMS on the
    port longeron and the FTS on the RMS, is scene.xml; load it with robots.load_scene_model().

    Collision bits (shared by all robots here; robots/README.md): 1 bay structure, 2 RMS, 4 FTS body,
    8 FTS left arm, 16 FTS right arm, 32 ORUs. Structure collides with everything but itself.
  -->
  <compiler angle="radian" autolimits="true"/>

  <!-- Zero g (on orbit); 2 ms step (JL-11, L3415: servo every 2 ms). -->
  <option gravity="0 0 0" timestep="0.002" integrator="implicitfast"/>

  <statistic center="-9 0 0" extent="20"/>

  <visual>
    <quality shadowsize="0" offsamples="0"/>
    <global offwidth="640" offheight="480" azimuth="150" elevation="-30"/>
    <!-- Headlight off: MuJoCo's OpenGL renderer uses at most 8 active lights, the headlight included
         (robots/README.md, "Lights"); the sun's ambient term lights the scene instead. -->
    <headlight active="0"/>
    <map znear="0.001" zfar="5"/>
  </visual>

  <default>
    <default class="bay">
      <default class="visual">
        <geom type="box" contype="0" conaffinity="0" group="2" density="0" material="bay_liner"/>
      </default>
      <default class="collision">
        <geom type="box" group="3" contype="1" conaffinity="62" density="0"/>
      </default>
      <default class="oru_visual">
        <geom type="box" contype="0" conaffinity="0" group="2" density="0" material="oru_foil"/>
      </default>
      <default class="oru_collision">
        <geom type="box" group="3" contype="32" conaffinity="63" density="0" friction="1.0 0.02 0.001"/>
      </default>
      <light directional="false" castshadow="false" cutoff="70" exponent="2" attenuation="1 0 0"
             diffuse="0.45 0.45 0.42" specular="0.05 0.05 0.05"/>
      <camera fovy="40"/>
    </default>
  </default>

  <asset>
    <texture name="skybox" type="skybox" builtin="gradient" rgb1="0.10 0.13 0.22" rgb2="0 0 0" width="64"
             height="64"/>
    <!-- Issue 20: a bay to judge depth by, in colours and geoms only (MuJoCo maps no 2-D texture onto a box, a cube
         texture stretched along an 18 m box aliased into streaks, and the station's 3-D view takes no textures):
         a mid grey-blue floor under the white robots, dark frame-station strips across it and sill bridge fittings
         every 2 m for distance along the bay, radiator-blue doors with their panel seams. -->
    <material name="bay_liner" rgba="0.86 0.86 0.83 1"/>
    <material name="bay_floor" rgba="0.58 0.61 0.66 1"/>
    <material name="bay_frame" rgba="0.36 0.38 0.43 1"/>
    <material name="bay_longeron" rgba="0.40 0.42 0.46 1"/>
    <material name="bay_bridge" rgba="0.25 0.26 0.29 1"/>
    <material name="bay_radiator" rgba="0.82 0.86 0.92 1" specular="0.5" shininess="0.6"/>
    <material name="bay_seam" rgba="0.45 0.48 0.55 1"/>
    <material name="worksite_trim" rgba="0.95 0.78 0.10 1"/>
    <material name="worksite_mark" rgba="0.95 0.95 0.95 1"/>
    <material name="bay_bulkhead" rgba="0.80 0.80 0.78 1"/>
    <material name="bay_window" rgba="0.04 0.06 0.10 0.85" specular="0.9" shininess="0.9"/>
    <material name="bay_door" rgba="0.92 0.92 0.92 1"/>
    <material name="bay_mpm" rgba="0.45 0.46 0.48 1"/>
    <material name="worksite_panel" rgba="0.30 0.42 0.60 1"/>
    <material name="worksite_truss" rgba="0.55 0.55 0.52 1"/>
    <material name="worksite_receptacle" rgba="0.20 0.21 0.23 1"/>
    <material name="oru_foil" rgba="0.82 0.66 0.30 1" specular="0.5"/>
    <material name="oru_handle" rgba="0.95 0.85 0.10 1"/>
    <material name="oru_spare_foil" rgba="0.70 0.72 0.76 1" specular="0.5"/>
  </asset>

  <worldbody>
    <light name="sun" directional="true" castshadow="false" pos="0 0 20" dir="0.3 -0.25 -1"
           ambient="0.24 0.24 0.25" diffuse="0.42 0.42 0.40" specular="0.05 0.05 0.05"/>

    <body name="bay" childclass="bay">
      <!-- Corner marks of the bay envelope: x 0 .. -18.3, y -2.3 .. +2.3 at the sill (public NASA data). -->
      <site name="bay_fwd_port_corner" pos="0 2.3 0" size="0.05" group="4"/>
      <site name="bay_fwd_stbd_corner" pos="0 -2.3 0" size="0.05" group="4"/>
      <site name="bay_aft_port_corner" pos="-18.3 2.3 0" size="0.05" group="4"/>
      <site name="bay_aft_stbd_corner" pos="-18.3 -2.3 0" size="0.05" group="4"/>

      <!-- U-shaped floor: a half-cylinder (radius 2.3 m) of 7 flat segments, starboard (-y) to port (+y). -->
      <geom name="bay_floor_0" class="visual" pos="-9.15 -2.2716 -0.5185" size="9.15 0.54 0.03" euler="-1.3464 0 0"/>
      <geom name="bay_floor_1" class="visual" pos="-9.15 -1.8217 -1.4527" size="9.15 0.54 0.03" euler="-0.8976 0 0"
            material="bay_floor"/>
      <geom name="bay_floor_2" class="visual" pos="-9.15 -1.0109 -2.0993" size="9.15 0.54 0.03" euler="-0.4488 0 0"
            material="bay_floor"/>
      <geom name="bay_floor_3" class="visual" pos="-9.15 0 -2.33" size="9.15 0.54 0.03" material="bay_floor"/>
      <geom name="bay_floor_4" class="visual" pos="-9.15 1.0109 -2.0993" size="9.15 0.54 0.03" euler="0.4488 0 0"
            material="bay_floor"/>
      <geom name="bay_floor_5" class="visual" pos="-9.15 1.8217 -1.4527" size="9.15 0.54 0.03" euler="0.8976 0 0"
            material="bay_floor"/>
      <geom name="bay_floor_6" class="visual" pos="-9.15 2.2716 -0.5185" size="9.15 0.54 0.03" euler="1.3464 0 0"/>
      <geom name="bay_floor_0_collision" class="collision" pos="-9.15 -2.2716 -0.5185" size="9.15 0.54 0.03"
            euler="-1.3464 0 0"/>
      <geom name="bay_floor_1_collision" class="collision" pos="-9.15 -1.8217 -1.4527" size="9.15 0.54 0.03"
            euler="-0.8976 0 0"/>
      <geom name="bay_floor_2_collision" class="collision" pos="-9.15 -1.0109 -2.0993" size="9.15 0.54 0.03"
            euler="-0.4488 0 0"/>
      <geom name="bay_floor_3_collision" class="collision" pos="-9.15 0 -2.33" size="9.15 0.54 0.03"/>
      <geom name="bay_floor_4_collision" class="collision" pos="-9.15 1.0109 -2.0993" size="9.15 0.54 0.03"
            euler="0.4488 0 0"/>
      <geom name="bay_floor_5_collision" class="collision" pos="-9.15 1.8217 -1.4527" size="9.15 0.54 0.03"
            euler="0.8976 0 0"/>
      <geom name="bay_floor_6_collision" class="collision" pos="-9.15 2.2716 -0.5185" size="9.15 0.54 0.03"
            euler="1.3464 0 0"/>

      <!-- Frame stations across the floor (the Orbiter's bay frames, spaced here for scale, clear of the worksite). -->
      <geom name="bay_frame_1_2" class="visual" pos="-3.0 -0.9974 -2.0714" size="0.06 0.54 0.002" euler="-0.4488 0 0"
            material="bay_frame"/>
      <geom name="bay_frame_1_3" class="visual" pos="-3.0 0.0000 -2.2990" size="0.06 0.54 0.002"
            material="bay_frame"/>
      <geom name="bay_frame_1_4" class="visual" pos="-3.0 0.9974 -2.0714" size="0.06 0.54 0.002" euler="0.4488 0 0"
            material="bay_frame"/>
      <geom name="bay_frame_2_2" class="visual" pos="-6.0 -0.9974 -2.0714" size="0.06 0.54 0.002" euler="-0.4488 0 0"
            material="bay_frame"/>
      <geom name="bay_frame_2_3" class="visual" pos="-6.0 0.0000 -2.2990" size="0.06 0.54 0.002"
            material="bay_frame"/>
      <geom name="bay_frame_2_4" class="visual" pos="-6.0 0.9974 -2.0714" size="0.06 0.54 0.002" euler="0.4488 0 0"
            material="bay_frame"/>
      <geom name="bay_frame_3_2" class="visual" pos="-13.0 -0.9974 -2.0714" size="0.06 0.54 0.002" euler="-0.4488 0 0"
            material="bay_frame"/>
      <geom name="bay_frame_3_3" class="visual" pos="-13.0 0.0000 -2.2990" size="0.06 0.54 0.002"
            material="bay_frame"/>
      <geom name="bay_frame_3_4" class="visual" pos="-13.0 0.9974 -2.0714" size="0.06 0.54 0.002" euler="0.4488 0 0"
            material="bay_frame"/>
      <geom name="bay_frame_4_2" class="visual" pos="-16.0 -0.9974 -2.0714" size="0.06 0.54 0.002" euler="-0.4488 0 0"
            material="bay_frame"/>
      <geom name="bay_frame_4_3" class="visual" pos="-16.0 0.0000 -2.2990" size="0.06 0.54 0.002"
            material="bay_frame"/>
      <geom name="bay_frame_4_4" class="visual" pos="-16.0 0.9974 -2.0714" size="0.06 0.54 0.002" euler="0.4488 0 0"
            material="bay_frame"/>

      <!-- Sill longerons along the top edges (TR-02: the RMS shoulder is bolted to the port longeron). -->
      <geom name="bay_longeron_port" class="visual" pos="-9.15 2.425 -0.125" size="9.15 0.125 0.125"
            material="bay_longeron"/>
      <geom name="bay_longeron_stbd" class="visual" pos="-9.15 -2.425 -0.125" size="9.15 0.125 0.125"
            material="bay_longeron"/>
      <geom name="bay_longeron_port_collision" class="collision" pos="-9.15 2.425 -0.125" size="9.15 0.125 0.125"/>
      <geom name="bay_longeron_stbd_collision" class="collision" pos="-9.15 -2.425 -0.125" size="9.15 0.125 0.125"/>

      <!-- Sill bridge fittings along the longerons' inner edges, about every 2 m (the payload trunnion bridges of
           public Shuttle data, evenly spaced here): scale along the bay in the 3-D view. -->
      <geom name="bay_sill_bridge_port_1" class="visual" pos="-2.0 2.32 0.03" size="0.08 0.06 0.03"
            material="bay_bridge"/>
      <geom name="bay_sill_bridge_stbd_1" class="visual" pos="-2.0 -2.32 0.03" size="0.08 0.06 0.03"
            material="bay_bridge"/>
      <geom name="bay_sill_bridge_stbd_2" class="visual" pos="-4.0 -2.32 0.03" size="0.08 0.06 0.03"
            material="bay_bridge"/>
      <geom name="bay_sill_bridge_port_3" class="visual" pos="-6.0 2.32 0.03" size="0.08 0.06 0.03"
            material="bay_bridge"/>
      <geom name="bay_sill_bridge_stbd_3" class="visual" pos="-6.0 -2.32 0.03" size="0.08 0.06 0.03"
            material="bay_bridge"/>
      <geom name="bay_sill_bridge_port_4" class="visual" pos="-8.0 2.32 0.03" size="0.08 0.06 0.03"
            material="bay_bridge"/>
      <geom name="bay_sill_bridge_stbd_4" class="visual" pos="-8.0 -2.32 0.03" size="0.08 0.06 0.03"
            material="bay_bridge"/>
      <geom name="bay_sill_bridge_port_5" class="visual" pos="-10.0 2.32 0.03" size="0.08 0.06 0.03"
            material="bay_bridge"/>
      <geom name="bay_sill_bridge_stbd_5" class="visual" pos="-10.0 -2.32 0.03" size="0.08 0.06 0.03"
            material="bay_bridge"/>
      <geom name="bay_sill_bridge_port_6" class="visual" pos="-12.0 2.32 0.03" size="0.08 0.06 0.03"
            material="bay_bridge"/>
      <geom name="bay_sill_bridge_stbd_6" class="visual" pos="-12.0 -2.32 0.03" size="0.08 0.06 0.03"
            material="bay_bridge"/>
      <geom name="bay_sill_bridge_port_7" class="visual" pos="-14.0 2.32 0.03" size="0.08 0.06 0.03"
            material="bay_bridge"/>
      <geom name="bay_sill_bridge_stbd_7" class="visual" pos="-14.0 -2.32 0.03" size="0.08 0.06 0.03"
            material="bay_bridge"/>
      <geom name="bay_sill_bridge_port_8" class="visual" pos="-16.0 2.32 0.03" size="0.08 0.06 0.03"
            material="bay_bridge"/>
      <geom name="bay_sill_bridge_stbd_8" class="visual" pos="-16.0 -2.32 0.03" size="0.08 0.06 0.03"
            material="bay_bridge"/>

      <!-- Manipulator positioning mechanism pedestals that cradle the stowed arm (ES-02, L7424); visual,
           clear of the stowed booms by 2 cm. -->
      <geom name="bay_mpm_fwd" class="visual" pos="-4.5 2.25 0.045" size="0.15 0.15 0.045" material="bay_mpm"/>
      <geom name="bay_mpm_mid" class="visual" pos="-11.0 2.25 0.045" size="0.15 0.15 0.045" material="bay_mpm"/>
      <geom name="bay_mpm_aft" class="visual" pos="-15.3 2.25 0.045" size="0.15 0.15 0.045" material="bay_mpm"/>

      <!-- Forward bulkhead (crew-cabin aft bulkhead): below the sill, and the cabin part above it with the
           two aft flight-deck windows the RMS operator looks through (TR-05, L7543; ES-04, L7449). -->
      <geom name="bay_fwd_bulkhead" class="visual" pos="0.05 0 -1.2" size="0.05 2.4 1.2" material="bay_bulkhead"/>
      <geom name="bay_fwd_bulkhead_cabin" class="visual" pos="0.05 0 0.7" size="0.05 1.6 0.7"
            material="bay_bulkhead"/>
      <geom name="bay_aft_window_port" class="visual" pos="-0.002 0.4 0.75" size="0.006 0.26 0.19"
            material="bay_window"/>
      <geom name="bay_aft_window_stbd" class="visual" pos="-0.002 -0.4 0.75" size="0.006 0.26 0.19"
            material="bay_window"/>
      <geom name="bay_fwd_bulkhead_collision" class="collision" pos="0.05 0 -1.2" size="0.05 2.4 1.2"/>
      <geom name="bay_fwd_bulkhead_cabin_collision" class="collision" pos="0.05 0 0.7" size="0.05 1.6 0.7"/>

      <!-- Aft bulkhead. -->
      <geom name="bay_aft_bulkhead" class="visual" pos="-18.35 0 -1.05" size="0.05 2.4 1.35" material="bay_bulkhead"/>
      <geom name="bay_aft_bulkhead_collision" class="collision" pos="-18.35 0 -1.05" size="0.05 2.4 1.35"/>

      <!-- Payload bay doors, open (radiator side up), hinged outboard of the longerons; visual only. -->
      <geom name="bay_door_port" class="visual" pos="-9.15 4.4 -0.03" size="9.15 1.8 0.03" euler="-0.06 0 0"
            material="bay_radiator"/>
      <geom name="bay_door_stbd" class="visual" pos="-9.15 -4.4 -0.03" size="9.15 1.8 0.03" euler="0.06 0 0"
            material="bay_radiator"/>
      <!-- The seams between each door's four radiator panels (public Shuttle data: four deployable panels a
           side), on the door's upper face. -->
      <geom name="bay_radiator_seam_port_1" class="visual" pos="-4.575 4.4 0.002" size="0.04 1.8 0.005"
            euler="-0.06 0 0" material="bay_seam"/>
      <geom name="bay_radiator_seam_port_2" class="visual" pos="-9.15 4.4 0.002" size="0.04 1.8 0.005"
            euler="-0.06 0 0" material="bay_seam"/>
      <geom name="bay_radiator_seam_port_3" class="visual" pos="-13.725 4.4 0.002" size="0.04 1.8 0.005"
            euler="-0.06 0 0" material="bay_seam"/>
      <geom name="bay_radiator_seam_stbd_1" class="visual" pos="-4.575 -4.4 0.002" size="0.04 1.8 0.005"
            euler="0.06 0 0" material="bay_seam"/>
      <geom name="bay_radiator_seam_stbd_2" class="visual" pos="-9.15 -4.4 0.002" size="0.04 1.8 0.005"
            euler="0.06 0 0" material="bay_seam"/>
      <geom name="bay_radiator_seam_stbd_3" class="visual" pos="-13.725 -4.4 0.002" size="0.04 1.8 0.005"
            euler="0.06 0 0" material="bay_seam"/>

      <!-- Payload-bay CCTV at each corner of the bay (TR-05, L7543), looking inward and down. This is
           their home pointing; pan/tilt/zoom are camera parameters the server slews (control.toml
           [cameras.ptz.*], server/sim/cameras.py). Camera names (not the Shuttle's A-D letters, which are NIS). -->
      <camera name="bay_fwd_port" pos="-0.25 2.05 -0.25" xyaxes="-0.2058 0.9786 0 -0.0735 -0.0154 0.9972"/>
      <camera name="bay_fwd_stbd" pos="-0.25 -2.05 -0.25" xyaxes="0.2058 0.9786 0 -0.0735 0.0154 0.9972"/>
      <camera name="bay_aft_port" pos="-18.05 2.05 -0.25" xyaxes="-0.1824 -0.9832 0 0.0306 -0.0057 0.9995"/>
      <camera name="bay_aft_stbd" pos="-18.05 -2.05 -0.25" xyaxes="0.1824 -0.9832 0 0.0306 0.0057 0.9995"/>

      <!-- Bay floodlights the operator switches (TR-05, L7543): forward, mid and aft on each side wall, just
           below the sill, aimed inward and down. The aft pair starts switched off, so that sun + 4 floods +
           the 2 FTS work lights = 7 active lights, within the renderer's 8 (robots/README.md, "Lights"). -->
      <light name="bay_flood_fwd_port" pos="-2.5 2.15 -0.3" dir="0 -0.7844 -0.6202"/>
      <light name="bay_flood_fwd_stbd" pos="-2.5 -2.15 -0.3" dir="0 0.7844 -0.6202"/>
      <light name="bay_flood_mid_port" pos="-9.15 2.15 -0.3" dir="0 -0.7844 -0.6202"/>
      <light name="bay_flood_mid_stbd" pos="-9.15 -2.15 -0.3" dir="0 0.7844 -0.6202"/>
      <light name="bay_flood_aft_port" pos="-15.8 2.15 -0.3" dir="0 -0.7844 -0.6202" active="false"/>
      <light name="bay_flood_aft_stbd" pos="-15.8 -2.15 -0.3" dir="0 0.7844 -0.6202" active="false"/>

      <!-- FTS worksite (assumption; ORU changeout is the seed's task, JK-02 L4514, SW-10 L2870): a task
           panel on a truss pallet on the centreline in the aft half of the bay, panel top at z = -0.6,
           with an ORU receptacle (port side) and a stowage slot (starboard side), open boxes 5 mm wider
           than the ORU on every side. Frame: origin at the panel top centre. -->
      <body name="worksite" pos="-10 0 -0.6">
        <geom name="worksite_panel" class="visual" pos="0 0 -0.03" size="0.6 0.8 0.03" material="worksite_panel"/>
        <geom name="worksite_truss" class="visual" pos="0 0 -0.84" size="0.3 0.45 0.78" material="worksite_truss"/>
        <geom name="worksite_pallet" class="visual" pos="0 0 -1.66" size="0.6 0.42 0.04" material="worksite_truss"/>
        <!-- A yellow edge trim round the task panel and white alignment marks fore and aft of each slot: the panel's
             outline and the slots read at a glance in the bay cameras and the 3-D view. -->
        <geom name="worksite_trim_fwd" class="visual" pos="0.59 0 0.002" size="0.02 0.8 0.002" material="worksite_trim"/>
        <geom name="worksite_trim_aft" class="visual" pos="-0.59 0 0.002" size="0.02 0.8 0.002" material="worksite_trim"/>
        <geom name="worksite_trim_port" class="visual" pos="0 0.79 0.002" size="0.6 0.02 0.002" material="worksite_trim"/>
        <geom name="worksite_trim_stbd" class="visual" pos="0 -0.79 0.002" size="0.6 0.02 0.002" material="worksite_trim"/>
        <geom name="worksite_mark_receptacle" class="visual" pos="-0.3 0.3 0.002" size="0.08 0.01 0.002"
              material="worksite_mark"/>
        <geom name="worksite_mark_stow" class="visual" pos="-0.3 -0.3 0.002" size="0.08 0.01 0.002"
              material="worksite_mark"/>
        <geom name="worksite_panel_collision" class="collision" pos="0 0 -0.03" size="0.6 0.8 0.03"/>
        <geom name="worksite_truss_collision" class="collision" pos="0 0 -0.84" size="0.3 0.45 0.78"/>

        <body name="receptacle" pos="0 0.3 0">
          <geom name="receptacle_floor" class="visual" pos="0 0 0.01" size="0.175 0.175 0.01"
                material="worksite_receptacle"/>
          <geom name="receptacle_wall_fwd" class="visual" pos="0.165 0 0.08" size="0.01 0.175 0.06"
                material="worksite_receptacle"/>
          <geom name="receptacle_wall_aft" class="visual" pos="-0.165 0 0.08" size="0.01 0.175 0.06"
                material="worksite_receptacle"/>
          <geom name="receptacle_wall_port" class="visual" pos="0 0.165 0.08" size="0.155 0.01 0.06"
                material="worksite_receptacle"/>
          <geom name="receptacle_wall_stbd" class="visual" pos="0 -0.165 0.08" size="0.155 0.01 0.06"
                material="worksite_receptacle"/>
          <geom name="receptacle_floor_collision" class="collision" pos="0 0 0.01" size="0.175 0.175 0.01"/>
          <geom name="receptacle_wall_fwd_collision" class="collision" pos="0.165 0 0.08" size="0.01 0.175 0.06"/>
          <geom name="receptacle_wall_aft_collision" class="collision" pos="-0.165 0 0.08" size="0.01 0.175 0.06"/>
          <geom name="receptacle_wall_port_collision" class="collision" pos="0 0.165 0.08" size="0.155 0.01 0.06"/>
          <geom name="receptacle_wall_stbd_collision" class="collision" pos="0 -0.165 0.08" size="0.155 0.01 0.06"/>
          <!-- The seated ORU pose: ORU frame (bottom-face centre, z up) 1 mm above the receptacle floor. -->
          <site name="receptacle_target" pos="0 0 0.021" size="0.02" group="4"/>
        </body>

        <body name="stow_slot" pos="0 -0.3 0">
          <geom name="stow_slot_floor" class="visual" pos="0 0 0.01" size="0.175 0.175 0.01"
                material="worksite_receptacle"/>
          <geom name="stow_slot_wall_fwd" class="visual" pos="0.165 0 0.08" size="0.01 0.175 0.06"
                material="worksite_receptacle"/>
          <geom name="stow_slot_wall_aft" class="visual" pos="-0.165 0 0.08" size="0.01 0.175 0.06"
                material="worksite_receptacle"/>
          <geom name="stow_slot_wall_port" class="visual" pos="0 0.165 0.08" size="0.155 0.01 0.06"
                material="worksite_receptacle"/>
          <geom name="stow_slot_wall_stbd" class="visual" pos="0 -0.165 0.08" size="0.155 0.01 0.06"
                material="worksite_receptacle"/>
          <geom name="stow_slot_floor_collision" class="collision" pos="0 0 0.01" size="0.175 0.175 0.01"/>
          <geom name="stow_slot_wall_fwd_collision" class="collision" pos="0.165 0 0.08" size="0.01 0.175 0.06"/>
          <geom name="stow_slot_wall_aft_collision" class="collision" pos="-0.165 0 0.08" size="0.01 0.175 0.06"/>
          <geom name="stow_slot_wall_port_collision" class="collision" pos="0 0.165 0.08" size="0.155 0.01 0.06"/>
          <geom name="stow_slot_wall_stbd_collision" class="collision" pos="0 -0.165 0.08" size="0.155 0.01 0.06"/>
          <site name="stow_target" pos="0 0 0.021" size="0.02" group="4"/>
        </body>
      </body>
    </body>

    <!-- ORUs (assumption): 0.3 x 0.3 x 0.2 m, 20 kg, free bodies. Frame at the bottom-face centre, z up.
         qpos0 (and the scene's home) seats each exactly on its target site, floating 1 mm above the floor
         and 5 mm from every wall, so nothing touches it until the FTS does. Handle: a bar on two posts,
         5 cm above the top face; geom oru_handle / oru_spare_handle is the part to grasp. -->
    <body name="oru" pos="-10 0.3 -0.579" childclass="bay">
      <freejoint name="oru_free"/>
      <inertial pos="0 0 0.1" mass="20" diaginertia="0.2167 0.2167 0.3"/>
      <geom name="oru_box" class="oru_visual" pos="0 0 0.1" size="0.15 0.15 0.1"/>
      <geom name="oru_handle_post_fwd" class="oru_visual" pos="0.09 0 0.225" size="0.012 0.012 0.025"
            material="oru_handle"/>
      <geom name="oru_handle_post_aft" class="oru_visual" pos="-0.09 0 0.225" size="0.012 0.012 0.025"
            material="oru_handle"/>
      <geom name="oru_handle_visual" class="oru_visual" pos="0 0 0.262" size="0.102 0.013 0.013"
            material="oru_handle"/>
      <geom name="oru_label" class="oru_visual" pos="0.151 0 0.1" size="0.002 0.08 0.05" material="worksite_mark"/>
      <geom name="oru_box_collision" class="oru_collision" pos="0 0 0.1" size="0.15 0.15 0.1"/>
      <geom name="oru_handle" class="oru_collision" pos="0 0 0.262" size="0.102 0.013 0.013"/>
    </body>
    <body name="oru_spare" pos="-10 -0.3 -0.579" childclass="bay">
      <freejoint name="oru_spare_free"/>
      <inertial pos="0 0 0.1" mass="20" diaginertia="0.2167 0.2167 0.3"/>
      <geom name="oru_spare_box" class="oru_visual" pos="0 0 0.1" size="0.15 0.15 0.1" material="oru_spare_foil"/>
      <geom name="oru_spare_handle_post_fwd" class="oru_visual" pos="0.09 0 0.225" size="0.012 0.012 0.025"
            material="oru_handle"/>
      <geom name="oru_spare_handle_post_aft" class="oru_visual" pos="-0.09 0 0.225" size="0.012 0.012 0.025"
            material="oru_handle"/>
      <geom name="oru_spare_handle_visual" class="oru_visual" pos="0 0 0.262" size="0.102 0.013 0.013"
            material="oru_handle"/>
      <geom name="oru_spare_label" class="oru_visual" pos="0.151 0 0.1" size="0.002 0.08 0.05"
            material="worksite_mark"/>
      <geom name="oru_spare_box_collision" class="oru_collision" pos="0 0 0.1" size="0.15 0.15 0.1"/>
      <geom name="oru_spare_handle" class="oru_collision" pos="0 0 0.262" size="0.102 0.013 0.013"/>
    </body>
  </worldbody>
</mujoco>
