"""RobotSceneView on a real loopback viser server, checked against MuJoCo forward kinematics run here."""

from __future__ import annotations

import io
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import mujoco
import numpy as np
import pytest
import trimesh
import viser

from workstation_ui.views.scene3d import RobotSceneView, body_visual_mesh

# Everything the view must handle: a plane, a group-3 collision geom and an invisible geom that must not
# be drawn, a body welded to world, a hinge arm, a welded child of a moving body, a leader/follower pair
# coupled by a joint equality with an offset, a free box with a mesh, and a moving body with nothing to draw.
MJCF = """
<mujoco model="scene3d_test">
  <compiler angle="radian"/>
  <asset>
    <material name="red" rgba="1 0 0 1"/>
    <mesh name="tet" vertex="0 0 0  0.1 0 0  0 0.1 0  0 0 0.1"/>
  </asset>
  <worldbody>
    <geom name="floor" type="plane" size="2 2 0.1" rgba="0.2 0.2 0.2 1"/>
    <geom name="world_collision" type="box" size="5 5 5" pos="0 0 -10" group="3"/>
    <body name="bay" pos="0 0 0.1">
      <geom type="box" size="1 0.5 0.1" rgba="0.9 0.9 0.9 1"/>
      <geom type="sphere" size="0.05" pos="0 0 30" rgba="1 1 1 0"/>
    </body>
    <body name="link1" pos="0 0 0.5">
      <joint name="j1" type="hinge" axis="0 0 1"/>
      <geom type="capsule" fromto="0 0 0 1 0 0" size="0.05" rgba="0 0 1 1"/>
      <body name="link2" pos="1 0 0" euler="0.3 0 0">
        <joint name="j2" type="hinge" axis="0 1 0"/>
        <geom type="cylinder" fromto="0 0 0 0.8 0 0" size="0.04" material="red"/>
        <geom type="box" size="0.3 0.3 0.3" group="3"/>
        <body name="camera_mount" pos="0.4 0 0.05">
          <geom type="ellipsoid" size="0.02 0.03 0.04"/>
        </body>
        <body name="finger_leader" pos="0.8 0 0">
          <joint name="finger" type="slide" axis="0 1 0" range="0 0.05"/>
          <geom type="box" size="0.01 0.01 0.03"/>
        </body>
        <body name="finger_follower" pos="0.8 0 0">
          <joint name="finger_follower" type="slide" axis="0 1 0" ref="0.002"/>
          <geom type="box" size="0.01 0.01 0.03"/>
        </body>
      </body>
    </body>
    <body name="ghost" pos="0 2 0">
      <joint name="ghost_j" type="hinge"/>
      <geom type="sphere" size="0.1" rgba="1 1 1 0"/>
    </body>
    <body name="oru" pos="2 0 1">
      <freejoint name="oru_free"/>
      <geom type="box" size="0.2 0.2 0.2"/>
      <geom type="mesh" mesh="tet" pos="0 0 0.2"/>
    </body>
  </worldbody>
  <equality>
    <joint joint1="finger_follower" joint2="finger" polycoef="0.01 -1 0 0 0"/>
  </equality>
</mujoco>
"""

MOVING = {"link1", "link2", "camera_mount", "finger_leader", "finger_follower", "oru"}


@pytest.fixture
def model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(MJCF)




class PoseSpy:
    """Records every pose assignment on any GlbHandle, and whether it happened inside `server.atomic()`."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch, server: viser.ViserServer) -> None:
        self.calls: list[tuple[str, str, bool]] = []
        self.batches = 0
        self._depth = 0
        for attr in ("position", "wxyz"):
            monkeypatch.setattr(viser.GlbHandle, attr, self._spy(getattr(viser.GlbHandle, attr), attr))
        original_atomic = server.atomic

        @contextmanager
        def atomic() -> Iterator[None]:
            self.batches += 1
            self._depth += 1
            try:
                with original_atomic():
                    yield
            finally:
                self._depth -= 1

        monkeypatch.setattr(server, "atomic", atomic)

    def _spy(self, prop: property, attr: str) -> property:
        def setter(handle: Any, value: Any) -> None:
            self.calls.append((handle.name, attr, self._depth > 0))
            assert prop.fset is not None
            prop.fset(handle, value)

        return property(prop.fget, setter)

    def reset(self) -> None:
        self.calls.clear()
        self.batches = 0

    def nodes(self) -> set[str]:
        return {name.rsplit("/", 1)[1] for name, _, _ in self.calls}


@pytest.fixture
def spy(monkeypatch: pytest.MonkeyPatch, server: viser.ViserServer) -> PoseSpy:
    return PoseSpy(monkeypatch, server)


def fk(model: mujoco.MjModel, set_q: Callable[[mujoco.MjData], None]) -> mujoco.MjData:
    data = mujoco.MjData(model)
    set_q(data)
    mujoco.mj_kinematics(model, data)
    return data


def qset(model: mujoco.MjModel, **q: float) -> Callable[[mujoco.MjData], None]:
    def apply(data: mujoco.MjData) -> None:
        for name, value in q.items():
            data.qpos[model.joint(name).qposadr[0]] = value

    return apply


def assert_pose(view: RobotSceneView, data: mujoco.MjData, body: str) -> None:
    handle = view.handles[body]
    np.testing.assert_allclose(handle.position, data.body(body).xpos, atol=1e-9, err_msg=body)
    np.testing.assert_allclose(handle.wxyz, data.body(body).xquat, atol=1e-9, err_msg=body)


def glb_mesh(handle: viser.GlbHandle) -> trimesh.Trimesh:
    loaded = trimesh.load(io.BytesIO(handle.glb_data), file_type="glb")
    return loaded.to_geometry() if isinstance(loaded, trimesh.Scene) else loaded


def test_one_static_node_and_one_node_per_drawn_moving_body(
    server: viser.ViserServer, model: mujoco.MjModel, monkeypatch: pytest.MonkeyPatch
) -> None:
    added: list[str] = []
    original = server.scene.add_mesh_trimesh

    def record(name: str, mesh: trimesh.Trimesh, **kwargs: Any) -> viser.GlbHandle:
        added.append(name)
        return original(name, mesh, **kwargs)

    monkeypatch.setattr(server.scene, "add_mesh_trimesh", record)
    view = RobotSceneView(server, model, root="/bay")

    assert sorted(added) == sorted(["/bay/static", *(f"/bay/{b}" for b in MOVING)])
    assert set(view.body_names) == MOVING  # ghost draws nothing, bay is merged into static
    assert view.static_handle is not None and view.static_handle.name == "/bay/static"
    assert set(view.joint_names) == {"j1", "j2", "finger", "finger_follower", "ghost_j"}


def test_static_mesh_is_in_world_frame_without_collision_or_invisible_geoms(
    server: viser.ViserServer, model: mujoco.MjModel
) -> None:
    view = RobotSceneView(server, model)
    assert view.static_handle is not None
    static = glb_mesh(view.static_handle)
    # floor plane (+-2, z=0) and the bay box (+-1 x +-0.5, z 0..0.2); the 10 m collision box and the
    # transparent sphere 30 m up would stretch these bounds if they were drawn.
    np.testing.assert_allclose(static.bounds, [[-2, -2, 0], [2, 2, 0.2]], atol=1e-6)
    np.testing.assert_allclose(view.static_handle.position, 0.0)
    np.testing.assert_allclose(view.static_handle.wxyz, [1, 0, 0, 0])


def test_body_meshes_are_in_the_body_frame_with_geom_and_material_colours(model: mujoco.MjModel) -> None:
    link1 = body_visual_mesh(model, model.body("link1").id)
    assert link1 is not None
    np.testing.assert_allclose(link1.bounds, [[-0.05, -0.05, -0.05], [1.05, 0.05, 0.05]], atol=1e-6)
    assert len(link1.faces) < 400
    assert {tuple(c) for c in link1.visual.vertex_colors} == {(0, 0, 255, 255)}

    link2 = body_visual_mesh(model, model.body("link2").id)
    assert link2 is not None
    np.testing.assert_allclose(link2.bounds[:, 0], [0.0, 0.8], atol=1e-6)  # the 0.3 m collision box is gone
    assert {tuple(c) for c in link2.visual.vertex_colors} == {(255, 0, 0, 255)}  # from the material

    oru = body_visual_mesh(model, model.body("oru").id)
    assert oru is not None
    # The box reaches z=0.2 and the tetrahedron, placed at z=0.2 in the body, tops out 0.1 above that.
    np.testing.assert_allclose(oru.bounds[1], [0.2, 0.2, 0.3], atol=1e-6)

    assert body_visual_mesh(model, model.body("ghost").id) is None


def test_initial_poses_match_qpos0(server: viser.ViserServer, model: mujoco.MjModel) -> None:
    view = RobotSceneView(server, model)
    expected = fk(
        model, qset(model, finger_follower=model.qpos0[model.joint("finger_follower").qposadr[0]] + 0.01)
    )
    for body in MOVING:
        assert_pose(view, expected, body)


def test_update_moves_the_arm_to_independent_forward_kinematics(
    server: viser.ViserServer, model: mujoco.MjModel, spy: PoseSpy
) -> None:
    view = RobotSceneView(server, model)
    before = view.handles["link2"].position.copy()
    spy.reset()

    view.update({"j1": 0.5})

    expected = fk(model, qset(model, j1=0.5, finger_follower=0.012))
    for body in ("link1", "link2", "camera_mount", "finger_leader", "finger_follower"):
        assert_pose(view, expected, body)
    assert not np.allclose(view.handles["link2"].position, before)
    assert spy.nodes() == {"link1", "link2", "camera_mount", "finger_leader", "finger_follower"}
    assert spy.batches == 1 and all(inside for _, _, inside in spy.calls)

    view.update({"j2": -0.4})  # j1 keeps its last value
    assert_pose(view, fk(model, qset(model, j1=0.5, j2=-0.4, finger_follower=0.012)), "finger_leader")


def test_follower_finger_tracks_its_leader_per_polycoef(
    server: viser.ViserServer, model: mujoco.MjModel
) -> None:
    view = RobotSceneView(server, model)
    view.update({"j1": 0.2, "finger": 0.03})

    ref = float(model.qpos0[model.joint("finger_follower").qposadr[0]])
    follower_q = ref + 0.01 - 0.03  # MuJoCo couples offsets from qpos0: q1 - ref1 = c0 + c1 (q2 - ref2)
    expected = fk(model, qset(model, j1=0.2, finger=0.03, finger_follower=follower_q))
    assert_pose(view, expected, "finger_leader")
    assert_pose(view, expected, "finger_follower")

    # MuJoCo itself agrees: the equality constraint has no residual at the pose the view shows.
    data = mujoco.MjData(model)
    qset(model, j1=0.2, finger=0.03, finger_follower=follower_q)(data)
    mujoco.mj_forward(model, data)
    rows = data.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY
    assert rows.sum() == 1
    np.testing.assert_allclose(data.efc_pos[rows], 0.0, atol=1e-12)


def test_unknown_names_are_counted_and_ignored(server: viser.ViserServer, model: mujoco.MjModel) -> None:
    view = RobotSceneView(server, model)
    view.update({"j1": 0.1, "rms_shoulder_yaw": 1.0, "oru_free": 0.0})
    assert view.unknown_joints == {"rms_shoulder_yaw", "oru_free"}
    assert_pose(view, fk(model, qset(model, j1=0.1, finger_follower=0.012)), "link2")


def test_a_repeated_update_pushes_nothing(
    server: viser.ViserServer, model: mujoco.MjModel, spy: PoseSpy
) -> None:
    view = RobotSceneView(server, model)
    spy.reset()  # node creation assigns poses too
    view.update({"j1": 0.7, "j2": 0.1})
    assert len(spy.calls) == 2 * 5  # position and wxyz for each body downstream of j1: the spy sees pushes

    spy.reset()
    view.update({"j1": 0.7, "j2": 0.1})
    view.update({"j1": 0.7 + 1e-9})  # below the threshold
    assert spy.calls == [] and spy.batches == 0

    view.update({"finger": 0.02})  # a still arm: only the fingers move
    assert spy.nodes() == {"finger_leader", "finger_follower"}


def test_update_free_places_the_free_body(
    server: viser.ViserServer, model: mujoco.MjModel, spy: PoseSpy
) -> None:
    view = RobotSceneView(server, model)
    spy.reset()
    wxyz = np.array([1.0, 0.0, 0.0, 1.0])
    view.update_free("oru", (1.0, 2.0, 3.0), 2.0 * wxyz)  # unnormalised on purpose

    np.testing.assert_allclose(view.handles["oru"].position, [1, 2, 3], atol=1e-12)
    np.testing.assert_allclose(view.handles["oru"].wxyz, wxyz / np.linalg.norm(wxyz), atol=1e-12)
    assert spy.nodes() == {"oru"}
    with pytest.raises(KeyError):
        view.update_free("link1", (0, 0, 0), (1, 0, 0, 0))


def test_non_finite_values_keep_the_last_pose(server: viser.ViserServer, model: mujoco.MjModel) -> None:
    view = RobotSceneView(server, model)
    view.update({"j1": 0.3})
    view.update({"j1": float("nan")})
    assert_pose(view, fk(model, qset(model, j1=0.3, finger_follower=0.012)), "link2")


def test_remove_takes_every_node_out(
    server: viser.ViserServer, model: mujoco.MjModel, monkeypatch: pytest.MonkeyPatch
) -> None:
    view = RobotSceneView(server, model)
    removed: list[str] = []
    original = viser.GlbHandle.remove

    def remove(handle: viser.GlbHandle) -> None:
        removed.append(handle.name)
        original(handle)

    monkeypatch.setattr(viser.GlbHandle, "remove", remove)
    view.remove()
    assert sorted(removed) == sorted(["/world/static", *(f"/world/{b}" for b in MOVING)])
    assert view.body_names == () and view.static_handle is None
    view.update({"j1": 1.0})  # nothing left to move, and no error
