"""FoxgloveDeriver on a real sim: the derived transforms put every body where MuJoCo has it, the joints are the
state's, the scene decodes with Foxglove's own protobuf schema, C&W logs once per change; and the layout file."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import msgspec
import mujoco
import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from recording.foxglove import (
    CALIBRATION_TOPIC,
    REGION_ENTITY_PREFIX,
    WORLD_FRAME,
    FoxgloveDeriver,
    calibration_topic,
    layout,
)
from recording.model import CW_TOPIC, JOINTS_TOPIC, SCENE_TOPIC, TF_TOPIC
from robots.visuals import Kinematics, body_visual_geoms, is_static_body
from server.bridge.local import LocalRobot
from server.protocol import messages as msg
from server.sim import SimLoop
from server.sim.world import World

LAYOUT_FILE = Path(__file__).resolve().parents[2] / "docs" / "foxglove" / "fts-workstation-layout.json"
DRIVEN = {"fts_left_shoulder_yaw": 0.35, "fts_left_elbow_pitch": 0.7, "fts_left_wrist_pitch": -0.4,
          "fts_head_pan": 0.3}


def decode(message: Any) -> Any:
    """The message decoded by protobuf from its Foxglove schema (the FileDescriptorSet Foxglove itself reads)."""
    schema = message.get_schema()
    assert schema.encoding == "protobuf"
    pool = descriptor_pool.DescriptorPool()
    for f in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
        pool.Add(f)
    cls = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))
    return cls.FromString(message.encode())


def by_topic(items: list[tuple[str, Any]]) -> dict[str, list[Any]]:
    out: dict[str, list[Any]] = {}
    for topic, message in items:
        out.setdefault(topic, []).append(decode(message))
    return out


@pytest.fixture(scope="module")
def world() -> World:
    """The rigid RMS: the booms' flex joints are not in the state (the station's 3-D view draws the rigid arm
    too), so only a rigid sim puts the tools exactly where the state's joints do."""
    return SimLoop(World(flex=False)).world


@pytest.fixture(scope="module")
def robot(world: World) -> Iterator[LocalRobot]:
    """The sim with the left arm and the head driven away from home and settled there."""
    r = LocalRobot(world)
    for joint, q in DRIVEN.items():
        r.loop.set_joint_target(joint, q)
    r.loop.set_camera_ptz("bay_aft_port", pan=20.0, tilt=-10.0)
    for _ in range(150):
        r.step(0.02)
    yield r
    r.close()


@pytest.fixture(scope="module")
def deriver() -> FoxgloveDeriver:
    return FoxgloveDeriver()


def transforms(deriver: FoxgloveDeriver, state: msg.State) -> dict[str, Any]:
    tf = by_topic(deriver.state(state, 1_000))[TF_TOPIC]
    assert len(tf) == 1
    return {t.child_frame_id: t for t in tf[0].transforms}


def pose(t: Any) -> tuple[np.ndarray, np.ndarray]:
    """A transform as (position, wxyz)."""
    return (np.array([t.translation.x, t.translation.y, t.translation.z]),
            np.array([t.rotation.w, t.rotation.x, t.rotation.y, t.rotation.z]))


def rotate(wxyz: np.ndarray, v: np.ndarray) -> np.ndarray:
    out = np.empty(3)
    mujoco.mju_rotVecQuat(out, np.asarray(v, dtype=np.float64), wxyz)
    return out


def test_every_moving_body_has_a_transform_in_world(robot: LocalRobot, deriver: FoxgloveDeriver) -> None:
    m = deriver.model
    tf = transforms(deriver, robot.state)
    moving = {m.body(b).name for b in range(m.nbody) if not is_static_body(m, b)}
    assert moving <= set(tf) and moving
    assert set(tf) - moving == set(deriver.cameras)
    assert {t.parent_frame_id for t in tf.values()} == {WORLD_FRAME}
    assert all(t.timestamp.nanos == 1_000 and t.timestamp.seconds == 0 for t in tf.values())


def test_the_transforms_put_the_tool_sites_where_the_sim_reports_them(robot: LocalRobot,
                                                                      deriver: FoxgloveDeriver) -> None:
    state = robot.state
    assert state.joints["fts_left_elbow_pitch"].q == pytest.approx(DRIVEN["fts_left_elbow_pitch"], abs=0.05)
    m = deriver.model
    tf = transforms(deriver, state)
    for site in ("fts_left_tool", "fts_right_tool", "rms_end_effector"):
        s = m.site(site).id
        p, q = pose(tf[m.body(int(m.site_bodyid[s])).name])
        np.testing.assert_allclose(p + rotate(q, m.site_pos[s]), state.poses[site][:3], atol=1e-6)
    for oru in ("oru", "oru_spare"):  # free bodies come from the state's poses
        p, q = pose(tf[oru])
        np.testing.assert_allclose(p, state.poses[oru][:3], atol=1e-9)
        assert abs(float(np.dot(q, state.poses[oru][3:]))) == pytest.approx(1.0, abs=1e-9)


def test_a_moved_joint_moves_its_body_and_a_free_body_follows_its_pose(robot: LocalRobot,
                                                                       deriver: FoxgloveDeriver) -> None:
    state = robot.state
    before = pose(transforms(deriver, state)["fts_left_hand"])[0]
    joints = dict(state.joints)
    joints["fts_left_elbow_pitch"] = msg.JointSample(q=joints["fts_left_elbow_pitch"].q - 0.5, qd=0.0)
    oru = (1.0, 2.0, 3.0, 0.0, 1.0, 0.0, 0.0)
    tf = transforms(deriver, msgspec.structs.replace(state, joints=joints, poses={**state.poses, "oru": oru}))
    assert np.linalg.norm(pose(tf["fts_left_hand"])[0] - before) > 0.01
    np.testing.assert_allclose(pose(tf["oru"])[0], oru[:3])
    np.testing.assert_allclose(np.abs(pose(tf["oru"])[1]), np.abs(oru[3:]), atol=1e-12)


def test_a_camera_frame_is_the_optical_frame_of_the_sim_camera(robot: LocalRobot, world: World,
                                                              deriver: FoxgloveDeriver) -> None:
    state = robot.state
    assert state.cameras["bay_aft_port"].pan == pytest.approx(20.0)
    tf = transforms(deriver, state)
    # MuJoCo's own camera pose on the sim's model, whose cam_quat the sim has turned to the pan and tilt, at
    # the state's joints.
    m = world.model
    kin = Kinematics(m)
    kin.set_joints({name: j.q for name, j in state.joints.items()})
    kin.forward()
    mujoco.mj_camlight(m, kin.data)
    for cam in ("fts_head", "fts_left_wrist", "bay_aft_port"):
        p, q = pose(tf[cam])
        xmat = kin.data.cam_xmat[m.camera(cam).id].reshape(3, 3)
        np.testing.assert_allclose(p, kin.data.cam_xpos[m.camera(cam).id], atol=1e-9)
        # Optical: z is where the camera looks (MuJoCo's -z), y is image down (MuJoCo's -y).
        np.testing.assert_allclose(rotate(q, np.array([0.0, 0.0, 1.0])), -xmat[:, 2], atol=1e-9)
        np.testing.assert_allclose(rotate(q, np.array([0.0, 1.0, 0.0])), -xmat[:, 1], atol=1e-9)


def test_joint_states_carry_exactly_the_state_joints(robot: LocalRobot, deriver: FoxgloveDeriver) -> None:
    state = robot.state
    joints = by_topic(deriver.state(state, 5))[JOINTS_TOPIC]
    assert len(joints) == 1
    got = {j.name: (j.position, j.velocity) for j in joints[0].joints}
    assert got == {name: (j.q, j.qd) for name, j in state.joints.items()}
    assert len(got) == len(joints[0].joints)


def test_non_finite_values_are_skipped_not_fatal(robot: LocalRobot, deriver: FoxgloveDeriver) -> None:
    state = robot.state
    good = transforms(deriver, state)
    joints = dict(state.joints)
    joints["fts_left_elbow_pitch"] = msg.JointSample(q=math.nan, qd=0.0)
    joints["fts_left_wrist_pitch"] = msg.JointSample(q=0.1, qd=math.inf)
    bad = msgspec.structs.replace(state, joints=joints, poses={**state.poses, "oru": (math.nan,) * 7},
                                  cameras={"fts_head": msg.PtzSample(pan=math.nan, tilt=0.0, fovy=50.0)})
    items = by_topic(deriver.state(bad, 7))
    names = {j.name for j in items[JOINTS_TOPIC][0].joints}
    assert names == set(state.joints) - {"fts_left_elbow_pitch", "fts_left_wrist_pitch"}
    tf = {t.child_frame_id: t for t in items[TF_TOPIC][0].transforms}
    assert set(tf) == set(good)
    assert all(np.isfinite(np.concatenate(pose(t))).all() for t in tf.values())
    # The NaN joint kept its last value, so the forearm did not move.
    np.testing.assert_allclose(pose(tf["fts_left_forearm_link"])[0], pose(good["fts_left_forearm_link"])[0])
    np.testing.assert_allclose(pose(tf["oru"])[0], pose(good["oru"])[0])


def test_cw_logs_once_on_onset_and_once_on_clear(robot: LocalRobot) -> None:
    deriver = FoxgloveDeriver()
    caution = msg.Annunciation(id="rate_limit/fts_left_elbow_pitch", level="caution", text="ELBOW RATE LIMIT")
    warning = msg.Annunciation(id="estop", level="warning", text="EMERGENCY STOP")
    sequence: list[tuple[msg.Annunciation, ...]] = [(), (caution,), (caution,), (caution, warning), (warning,),
                                                    (warning,), ()]
    logs = []
    for i, cw in enumerate(sequence):
        out = by_topic(deriver.state(msgspec.structs.replace(robot.state, cw=cw), i))
        logs += [(i, log.level, log.name) for log in out.get(CW_TOPIC, [])]
        assert all(log.message for log in out.get(CW_TOPIC, []))
    level = decode_log_levels()
    assert logs == [(1, level["WARNING"], caution.id), (3, level["ERROR"], warning.id),
                    (4, level["INFO"], caution.id), (6, level["INFO"], warning.id)]


def decode_log_levels() -> dict[str, int]:
    from foxglove.messages import Log

    schema = Log.get_schema()
    pool = descriptor_pool.DescriptorPool()
    for f in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
        pool.Add(f)
    enum = pool.FindMessageTypeByName(schema.name).enum_types_by_name["Level"]
    return {v.name: v.number for v in enum.values}


def entities(deriver: FoxgloveDeriver, info: msg.Info | None) -> tuple[dict[str, Any], list[Any]]:
    items = deriver.scene(info, 42)
    scenes = [message for topic, message in items if topic == SCENE_TOPIC]
    assert len(scenes) == 1 and items[0][0] == SCENE_TOPIC
    update = decode(scenes[0])
    return {e.id: e for e in update.entities}, list(update.deletions)


def test_the_scene_has_an_entity_per_visual_body_in_its_frame(robot: LocalRobot, deriver: FoxgloveDeriver) -> None:
    m = deriver.model
    ents, _ = entities(deriver, robot.info())
    visual = {m.body(b).name: b for b in range(m.nbody) if body_visual_geoms(m, b)}
    assert {k for k in ents if not k.startswith(REGION_ENTITY_PREFIX)} == set(visual)
    for name, b in visual.items():
        e = ents[name]
        n_prims = len(e.cubes) + len(e.cylinders) + len(e.spheres) + len(e.triangles)
        assert n_prims >= len(body_visual_geoms(m, b))
        if is_static_body(m, b):
            assert (e.frame_id, e.frame_locked) == (WORLD_FRAME, False)
        else:
            assert (e.frame_id, e.frame_locked) == (name, True)
    # A box geom of a moving body keeps its size, pose and colour in the body frame.
    hand = m.body("fts_left_hand").id
    box = next(g for g in body_visual_geoms(m, hand) if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX)
    cube = next(c for c in ents["fts_left_hand"].cubes
                if np.allclose([c.pose.position.x, c.pose.position.y, c.pose.position.z], m.geom_pos[box]))
    np.testing.assert_allclose([cube.size.x, cube.size.y, cube.size.z], 2 * m.geom_size[box], rtol=1e-6)
    assert cube.color.a > 0


def test_the_regions_are_in_the_scene_and_a_dropped_one_is_deleted(robot: LocalRobot) -> None:
    deriver = FoxgloveDeriver()
    info = robot.info()
    assert info.regions
    ents, deletions = entities(deriver, info)
    for region in info.regions:
        e = ents[f"{REGION_ENTITY_PREFIX}{region.name}"]
        assert e.frame_id == WORLD_FRAME
        colours = [p.color.a for p in (*e.cubes, *e.spheres, *e.cylinders)]
        assert colours and all(0 < a < 1 for a in colours)
    assert deletions == []
    box = msg.Region(name="test_box", kind="keep_out", shape="box", position=(1.0, 2.0, 3.0),
                     quat=(1.0, 0.0, 0.0, 0.0), size=(0.1, 0.2, 0.3))
    broken = msg.Region(name="broken", kind="caution_region", shape="capsule", position=(0.0, 0.0, math.nan),
                        quat=(1.0, 0.0, 0.0, 0.0), size=(0.1,))
    ents, deletions = entities(deriver, msgspec.structs.replace(info, regions=(broken, box)))
    cube = ents["region/test_box"].cubes[0]
    assert (cube.size.x, cube.size.y, cube.size.z) == pytest.approx((0.2, 0.4, 0.6))
    assert (cube.pose.position.x, cube.pose.position.y, cube.pose.position.z) == (1.0, 2.0, 3.0)
    assert {d.id for d in deletions} == {f"{REGION_ENTITY_PREFIX}{r.name}" for r in info.regions}
    assert not [k for k in ents if k.startswith(REGION_ENTITY_PREFIX) and k != "region/test_box"]
    # No info yet: the bodies without regions.
    ents, _ = entities(FoxgloveDeriver(deriver.model), None)
    assert "fts_left_hand" in ents and not [k for k in ents if k.startswith(REGION_ENTITY_PREFIX)]


def test_each_geom_type_has_its_primitive() -> None:
    model = mujoco.MjModel.from_xml_string("""
<mujoco><asset><mesh name="tetra" vertex="0 0 0  1 0 0  0 1 0  0 0 1"/></asset>
<worldbody><geom type="plane" size="2 3 0.1" rgba="1 1 1 1"/>
<body name="link"><joint name="j" type="hinge"/>
  <geom type="capsule" size="0.05 0.2" pos="0 0 1" rgba="0 1 0 1"/>
  <geom type="sphere" size="0.1" group="3"/>
  <geom type="ellipsoid" size="0.1 0.2 0.3" pos="0 1 0"/>
  <geom type="mesh" mesh="tetra" pos="1 0 0"/>
</body></worldbody></mujoco>""")
    ents, _ = entities(FoxgloveDeriver(model), None)
    assert len(ents["world"].cubes) == 1  # a finite plane: a thin slab
    assert (ents["world"].cubes[0].size.x, ents["world"].cubes[0].size.y) == pytest.approx((4.0, 6.0))
    e = ents["link"]
    # The capsule as a cylinder and two spheres, the ellipsoid a sphere, the group-3 sphere not drawn.
    assert len(e.cylinders) == 1 and len(e.spheres) == 3 and not e.cubes
    ellipsoid = next(s for s in e.spheres if s.pose.position.y > 0.5)
    assert (ellipsoid.size.x, ellipsoid.size.y, ellipsoid.size.z) == pytest.approx((0.2, 0.4, 0.6))
    assert len(e.triangles) == 1 and len(e.triangles[0].indices) == 3 * model.mesh_facenum[0]
    e.spheres.remove(ellipsoid)
    assert sorted(s.pose.position.z for s in e.spheres) == pytest.approx([0.8, 1.2])
    c = e.cylinders[0]
    assert (c.size.x, c.size.z, c.color.g) == pytest.approx((0.1, 0.4, 1.0))
    tf = {t.child_frame_id for t in decode(FoxgloveDeriver(model).state(
        msg.State(seq=1, sim_time=0.0, wall_time=0.0, joints={"j": msg.JointSample(q=0.5, qd=0.0)}, mode={},
                  estop=False), 1)[0][1]).transforms}
    assert tf == {"link"}


def test_each_streamed_camera_has_a_calibration_that_follows_its_zoom(robot: LocalRobot) -> None:
    deriver = FoxgloveDeriver()
    info = robot.info()
    assert info.video.width > 0 and "bay_aft_port" in info.video.cameras
    calibrations = {topic: decode(message) for topic, message in deriver.scene(info, 1)
                    if topic.startswith(CALIBRATION_TOPIC)}
    assert set(calibrations) == {calibration_topic(c) for c in info.video.cameras if c in deriver.cameras}
    c = calibrations[calibration_topic("fts_head")]
    fovy = float(deriver.model.cam_fovy[deriver.model.camera("fts_head").id])
    assert (c.frame_id, c.width, c.height) == ("fts_head", info.video.width, info.video.height)
    assert c.K[4] == pytest.approx(0.5 * info.video.height / math.tan(math.radians(fovy) / 2))
    assert (c.K[2], c.K[5]) == (info.video.width / 2, info.video.height / 2)
    state = robot.state
    assert not [t for t, _ in deriver.state(state, 2) if t.startswith(CALIBRATION_TOPIC)]  # nothing changed
    ptz = state.cameras["bay_aft_port"]
    zoomed = {**state.cameras, "bay_aft_port": msgspec.structs.replace(ptz, fovy=ptz.fovy / 2)}
    out = [(t, decode(m)) for t, m in deriver.state(msgspec.structs.replace(state, cameras=zoomed), 3)
           if t.startswith(CALIBRATION_TOPIC)]
    assert [t for t, _ in out] == [calibration_topic("bay_aft_port")]
    assert out[0][1].K[0] == pytest.approx(0.5 * info.video.height / math.tan(math.radians(ptz.fovy / 2) / 2))


def test_the_layout_file_is_the_generated_layout() -> None:
    committed = json.loads(LAYOUT_FILE.read_text())
    assert committed == layout()
    config = committed["configById"]

    def leaves(node: Any) -> Iterator[str]:
        if isinstance(node, str):
            yield node
        else:
            yield from leaves(node["first"])
            yield from leaves(node["second"])

    assert sorted(leaves(committed["layout"])) == sorted(config)
    assert config["3D!fts"]["followTf"] == WORLD_FRAME and SCENE_TOPIC in config["3D!fts"]["topics"]
    assert {c["imageMode"]["imageTopic"] for k, c in config.items() if k.startswith("Image!")} == {
        "fts/video/fts_head", "fts/video/fts_left_wrist", "fts/video/fts_right_wrist"}
    assert config["RosOut!cw"]["topicToRender"] == CW_TOPIC
    assert config["RawMessages!state"]["topicPath"] == "fts/state"
    assert all(p["value"].startswith(f"{JOINTS_TOPIC}.joints") for p in config["Plot!joints"]["paths"])
