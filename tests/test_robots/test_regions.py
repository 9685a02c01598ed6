"""Keep-out and caution regions (issue 16 item 3): the loader of regions.toml refuses bad input naming the file,
the region and the field; each region compiles into a geom MuJoCo's distance queries measure but contacts and
cameras ignore; the scene's own regions keep clear of the robots at home and one is reached by raising the RMS."""

from __future__ import annotations

import copy
import math
from pathlib import Path

import mujoco
import numpy as np
import pytest

import robots
from robots import RegionSpec
from server.sim import World
from server.sim.cameras import CameraRenderer, RenderSnapshot

GOOD = """
[[regions]]
name = "r1"
kind = "keep_out"
shape = "box"
position = [1.0, 2.0, 3.0]
size = [0.1, 0.2, 0.3]
why = "a test box"
"""


def write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


def region(**fields: object) -> str:
    """One [[regions]] table: GOOD's fields with ``fields`` replacing (or, given None, removing) them."""
    values: dict[str, object] = {"name": '"r1"', "kind": '"keep_out"', "shape": '"box"', "position": "[1.0, 2.0, 3.0]",
                                 "size": "[0.1, 0.2, 0.3]", "why": '"a test box"'}
    values.update(fields)
    return "[[regions]]\n" + "".join(f"{k} = {v}\n" for k, v in values.items() if v is not None)


@pytest.mark.parametrize(("text", "fragment"), [
    (region(kind='"no_go"'), "unknown kind 'no_go'"),
    (region(shape='"cone"'), "unknown shape 'cone'"),
    (region(size="[0.1, 0.2]"), "size (box): expected 3 numbers"),
    (region(shape='"sphere"'), "size (sphere): expected 1 number"),
    (region(shape='"capsule"', size="[0.1]"), "size (capsule): expected 2 numbers"),
    (region(size="[0.1, inf, 0.3]"), "size (box): must be finite"),
    (region(size="[0.1, nan, 0.3]"), "size (box): must be finite"),
    (region(size="[0.1, 0.0, 0.3]"), "size must be positive"),
    (region(shape='"sphere"', size="[-0.5]"), "size must be positive"),
    (region(size='["big", 0.2, 0.3]'), "size (box): expected 3 numbers"),
    (region(position="[1.0, 2.0]"), "position: expected 3 numbers"),
    (region(position="[1.0, nan, 2.0]"), "position: must be finite"),
    (region(quat="[2.0, 0.0, 0.0, 0.0]"), "quat must be of unit length"),
    (region(quat="[0.0, 0.0, 0.0, 0.0]"), "quat must be of unit length"),
    (region(quat="[1.0, 0.0, 0.0]"), "quat: expected 4 numbers"),
    (region(colour='"red"'), "unknown key(s) ['colour']"),
    (region(why=None), "missing ['why']"),
    (region(why='"  "'), "why must say the region's purpose"),
    (region() + region(), "duplicate name"),
])
def test_the_loader_refuses_bad_input_naming_the_file_the_region_and_the_field(tmp_path: Path, text: str,
                                                                               fragment: str) -> None:
    with pytest.raises(ValueError) as exc:
        robots.load_regions(write(tmp_path, text))
    message = str(exc.value)
    assert "bad.toml" in message and "region 'r1'" in message, message
    assert fragment in message, message


@pytest.mark.parametrize(("text", "fragment"), [
    (region(name='"Radiator Panel"'), "name must be snake_case"),
    (region(name="7"), "name must be snake_case"),
    (region(name=None), "regions[0]: missing ['name']"),
    (GOOD + "[colour]\nred = 1\n", "unknown top-level key(s) ['colour']"),
    ("regions = 3\n", "regions must be [[regions]] tables"),
    ("[[regions]\n", "not valid TOML"),
])
def test_the_loader_refuses_a_bad_name_or_file_naming_the_file(tmp_path: Path, text: str, fragment: str) -> None:
    with pytest.raises(ValueError) as exc:
        robots.load_regions(write(tmp_path, text))
    assert "bad.toml" in str(exc.value) and fragment in str(exc.value), str(exc.value)


def test_the_loader_reads_every_field_defaults_the_quat_and_normalises_it(tmp_path: Path) -> None:
    text = region() + region(name='"r2"', kind='"caution_region"', shape='"capsule"', size="[0.5, 2]",
                             quat="[0.7072, 0, 0, 0.7072]", position="[-1, 0, 0.5]")
    r1, r2 = robots.load_regions(write(tmp_path, text))
    assert r1 == RegionSpec("r1", "keep_out", "box", (1.0, 2.0, 3.0), (1.0, 0.0, 0.0, 0.0), (0.1, 0.2, 0.3),
                            "a test box")
    assert (r2.kind, r2.shape, r2.size, r2.position) == ("caution_region", "capsule", (0.5, 2.0), (-1.0, 0.0, 0.5))
    assert math.hypot(*r2.quat) == pytest.approx(1.0, abs=1e-15)
    assert r2.quat == pytest.approx((math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5)))
    assert r2.geom_name == "region_r2"


def test_the_scenes_regions_file_loads_and_says_why_each_region_is_there() -> None:
    regions = robots.load_regions()
    assert len(regions) >= 3
    assert {r.kind for r in regions} == {"keep_out", "caution_region"}
    assert any(r.kind == "keep_out" and r.shape == "box" for r in regions)
    for r in regions:
        assert "assumption" in r.why.lower(), f"{r.name}: the seed names no region; mark it an assumption"
    readme = (robots.robot_dir(robots.SCENE_ROBOT) / "README.md").read_text()
    assert all(f"`{r.name}`" in readme for r in regions), "README.md describes every region"


# The compiled regions, against the robots.

@pytest.fixture(scope="module")
def scene_world() -> World:
    return World()


@pytest.fixture(scope="module")
def bare_world() -> World:
    """The same scene without any region."""
    return World(regions=())


def fts_body(world: World) -> int:
    return world.model.geom("fts_body_collision").id


def test_each_region_is_a_massless_contact_free_group_4_geom_of_its_shape_size_and_pose(
        scene_world: World, bare_world: World) -> None:
    m = scene_world.model
    types = {"box": mujoco.mjtGeom.mjGEOM_BOX, "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
             "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE}
    assert set(scene_world.region_geoms) == {r.name for r in scene_world.regions}
    for r in scene_world.regions:
        g = scene_world.region_geoms[r.name]
        assert m.geom(g).name == f"region_{r.name}"
        assert (m.geom_contype[g], m.geom_conaffinity[g], m.geom_group[g]) == (0, 0, 4)
        assert m.geom_type[g] == types[r.shape] and m.geom_bodyid[g] == 0
        np.testing.assert_allclose(m.geom_size[g][:len(r.size)], r.size)
        np.testing.assert_allclose(scene_world.data.geom_xpos[g], r.position, atol=1e-12)
        xquat = np.empty(4)
        mujoco.mju_mat2Quat(xquat, scene_world.data.geom_xmat[g])
        assert abs(float(np.dot(xquat, r.quat))) == pytest.approx(1.0, abs=1e-9)  # q and -q are one rotation
        rgba = m.geom_rgba[g]
        assert rgba[3] == pytest.approx(0.25)
        assert (rgba[0] > rgba[1]) and (rgba[1] > 0.5 if r.kind == "caution_region" else rgba[1] < 0.2)
    np.testing.assert_array_equal(m.body_mass, bare_world.model.body_mass)
    np.testing.assert_array_equal(m.body_inertia, bare_world.model.body_inertia)
    assert m.ngeom == bare_world.model.ngeom + len(scene_world.regions)


@pytest.fixture(scope="module")
def probe_world() -> World:
    """Test regions at known places about the FTS body at home (a box 0.3 x 0.4 x 0.5 half extents, world-aligned
    or not): a sphere off one edge, a wide box 0.2 m above its highest point, a sphere around the left forearm."""
    home = World(regions=())
    d, m = home.data, home.model
    g = fts_body(home)
    p, rot, half = d.geom_xpos[g].copy(), d.geom_xmat[g].reshape(3, 3).copy(), m.geom_size[g].copy()
    top = p[2] + float(np.abs(rot[2]) @ half)  # the box's highest point
    edge = p + rot @ (half + np.array([0.5, 0.3, -half[2]]))  # 0.5 and 0.3 m off an edge, in its mid-plane
    forearm = d.geom_xpos[m.geom("fts_left_forearm_collision").id].copy()
    return World(regions=(
        RegionSpec("off_edge", "keep_out", "sphere", tuple(edge), (1.0, 0.0, 0.0, 0.0), (0.25,), "test"),
        RegionSpec("above", "caution_region", "box", (p[0], p[1], top + 0.2 + 0.5),
                   (math.cos(0.4), 0.0, 0.0, math.sin(0.4)), (3.0, 3.0, 0.5), "test"),
        RegionSpec("round_forearm", "keep_out", "sphere", tuple(forearm), (1.0, 0.0, 0.0, 0.0), (0.6,), "test"),
    ))


def test_mj_geom_distance_measures_a_region_like_any_geom(probe_world: World) -> None:
    m, d = probe_world.model, probe_world.data
    fromto = np.zeros(6)
    body = fts_body(probe_world)

    def distance(name: str, geom: int) -> float:
        return mujoco.mj_geomDistance(m, d, probe_world.region_geoms[name], geom, 10.0, fromto)

    assert distance("off_edge", body) == pytest.approx(math.hypot(0.5, 0.3) - 0.25, abs=1e-6)
    assert distance("above", body) == pytest.approx(0.2, abs=1e-6)
    forearm = m.geom("fts_left_forearm_collision").id
    assert distance("round_forearm", forearm) < -0.5, "the forearm is well inside that region"


def test_stepping_with_an_arm_inside_a_region_makes_no_contact(probe_world: World, bare_world: World) -> None:
    """The same motion of the left elbow, whose forearm sweeps inside ``round_forearm``, with and without the
    regions: the same contacts (none) and the same trajectory."""
    elbow = probe_world.joint("fts_left_elbow_pitch")
    i = probe_world.joint_index[elbow.name]
    runs = []
    for world in (probe_world, bare_world):
        world.reset()
        start = world.q()[i]
        world.data.ctrl[elbow.actuator_id] = start + 0.3
        contacts = []
        for _ in range(250):
            mujoco.mj_step(world.model, world.data)
            contacts.append(int(world.data.ncon))
        runs.append((contacts, world.q()))
    (with_regions, q_with), (without, q_without) = runs
    assert with_regions == without
    assert max(with_regions) == 0
    np.testing.assert_allclose(q_with, q_without, atol=1e-12)
    assert q_with[i] - start > 0.1, "the elbow moved"
    fromto = np.zeros(6)
    forearm = probe_world.model.geom("fts_left_forearm_collision").id
    inside = mujoco.mj_geomDistance(probe_world.model, probe_world.data, probe_world.region_geoms["round_forearm"],
                                    forearm, 10.0, fromto)
    assert inside < 0.0, "the forearm ended inside the region"
    probe_world.reset()


def test_the_camera_feeds_do_not_draw_regions(probe_world: World, bare_world: World) -> None:
    """The head camera looks down at the hands: the forearm's region (a 0.6 m sphere) would fill much of its view
    in group 4, and the feed's frame is the same as without it."""
    images = []
    for world in (probe_world, bare_world):
        world.reset()
        with CameraRenderer(copy.deepcopy(world.model), 160, 120) as renderer:
            renderer.load(RenderSnapshot.of(world.model, world.data))
            images.append(renderer.render("fts_head").copy())
    np.testing.assert_array_equal(images[0], images[1])
    option = mujoco.MjvOption()
    option.geomgroup[robots.REGION_GROUP] = 1
    with mujoco.Renderer(probe_world.model, 120, 160) as shown:
        shown.update_scene(probe_world.data, camera="fts_head", scene_option=option)
        assert not np.array_equal(shown.render(), images[0]), "the region would show if group 4 were drawn"


def robot_geoms(world: World) -> list[int]:
    m = world.model
    return [g for g in range(m.ngeom) if (m.geom_contype[g] or m.geom_conaffinity[g])
            and m.body(int(m.geom_bodyid[g])).name.startswith(("rms_", "fts_"))]


def nearest(world: World, a: list[int], b: list[int]) -> float:
    fromto = np.zeros(6)
    return min(mujoco.mj_geomDistance(world.model, world.data, i, j, 30.0, fromto) for i in a for j in b)


def test_every_scene_region_is_at_least_1_m_from_the_robots_at_home(scene_world: World) -> None:
    scene_world.reset()
    robot = robot_geoms(scene_world)
    for r in scene_world.regions:
        assert nearest(scene_world, [scene_world.region_geoms[r.name]], robot) >= 1.0, r.name


def test_raising_the_rms_shoulder_pitch_from_home_carries_the_fts_into_the_overhead_keep_out(
        scene_world: World) -> None:
    """What the clearance tests fly at: the overhead box, 2 m above the robots at home, is entered by raising the
    shoulder pitch alone (by 0.25 rad; the joint's limit is 2.53 rad), while no structure comes nearer."""
    w = scene_world
    w.reset()
    box = [w.region_geoms["overhead_stay_out"]]
    robot = robot_geoms(w)
    structure = [g for g in range(w.model.ngeom) if w.model.geom_contype[g] == 1]
    pitch = w.joint("rms_shoulder_pitch")
    home_box, home_structure = nearest(w, box, robot), nearest(w, structure, robot)
    assert 1.8 < home_box < 2.2
    home = float(w.data.qpos[pitch.qpos_adr])
    distances = []
    for delta in np.linspace(0.025, 0.3, 12):
        w.data.qpos[pitch.qpos_adr] = home + delta
        mujoco.mj_kinematics(w.model, w.data)
        distances.append(nearest(w, box, robot))
        assert nearest(w, structure, robot) >= home_structure - 1e-3
    assert all(b < a for a, b in zip([home_box, *distances], distances, strict=False)), distances
    assert distances[-1] < 0.0, "inside the box"
    w.reset()
