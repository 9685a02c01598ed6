"""Camera pan/tilt/zoom, operator lights and offscreen rendering, with real MuJoCo (EGL)."""

from __future__ import annotations

import copy
import math

import mujoco
import numpy as np
import pytest

from server.sim import OutOfRangeError, SimLoop, UnknownNameError
from server.sim.cameras import MAX_RENDER_LIGHTS, CameraRenderer
from server.sim.lights import LightBudgetError

PTZ_CAMERAS = {"bay_fwd_port", "bay_fwd_stbd", "bay_aft_port", "bay_aft_stbd", "rms_elbow", "fts_head"}
FLOODS = ("bay_flood_fwd_port", "bay_flood_fwd_stbd", "bay_flood_mid_port", "bay_flood_mid_stbd",
          "bay_flood_aft_port", "bay_flood_aft_stbd")
WORKLIGHTS = ("fts_worklight_left", "fts_worklight_right")


# ``loop`` (tests/test_server/conftest.py): a new loop on the reused world starts with cameras and lights as
# modelled.


@pytest.fixture(scope="module")
def renderer(world):
    # Created and used on the test's (main) thread: an EGL renderer is bound to its creator thread.
    with CameraRenderer(copy.deepcopy(world.model), 320, 240) as r:
        yield r


def frame(loop: SimLoop, renderer: CameraRenderer, camera: str) -> np.ndarray:
    renderer.load(loop.render_snapshot())
    return renderer.render(camera)


def cam_frame(loop: SimLoop, camera: str) -> np.ndarray:
    """The camera's world orientation (columns x, y, z) after the physics has run mj_camlight."""
    cid = mujoco.mj_name2id(loop.world.model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
    return loop.world.data.cam_xmat[cid].reshape(3, 3).copy()


# --- pan / tilt / zoom -----------------------------------------------------------------------------------


def test_ptz_cameras_and_their_limits_come_from_control_toml(loop: SimLoop) -> None:
    assert set(loop.cameras.names) == PTZ_CAMERAS
    pc = loop.cameras.controls["bay_aft_port"]
    assert pc.pan == (-170.0, 170.0) and pc.fovy == (8.0, 60.0) and pc.pan_rate == 15.0
    assert loop.snapshot().ptz["rms_elbow"] == (0.0, 0.0, 40.0)


def test_pan_tilt_and_zoom_slew_at_their_rates_and_land_exactly(loop: SimLoop) -> None:
    assert loop.set_camera_ptz("bay_aft_port", pan=30.0, fovy=20.0) == (30.0, 0.0, 20.0)
    for _ in range(10):
        loop.tick(0.1)
    pan, tilt, fovy = loop.snapshot().ptz["bay_aft_port"]
    assert pan == pytest.approx(15.0) and tilt == 0.0 and fovy == pytest.approx(30.0)  # 15 and 10 deg/s
    assert loop.world.model.cam_fovy[mujoco.mj_name2id(loop.world.model, mujoco.mjtObj.mjOBJ_CAMERA,
                                                       "bay_aft_port")] == pytest.approx(30.0)
    for _ in range(11):
        loop.tick(0.1)
    assert loop.snapshot().ptz["bay_aft_port"] == (30.0, 0.0, 20.0)
    assert loop.snapshot().ptz["bay_aft_stbd"] == (0.0, 0.0, 40.0)  # the others stay put


def test_pan_turns_about_the_mount_vertical_and_tilt_raises_the_view(loop: SimLoop) -> None:
    loop.tick(0.01)
    before = cam_frame(loop, "bay_fwd_port")
    loop.set_camera_ptz("bay_fwd_port", pan=20.0)
    loop.tick(2.0)
    after = cam_frame(loop, "bay_fwd_port")
    look0, look1 = -before[:, 2], -after[:, 2]
    assert look1[2] == pytest.approx(look0[2], abs=1e-9)  # same elevation: turned about world z
    heading = math.degrees(math.atan2(look1[1], look1[0]) - math.atan2(look0[1], look0[0]))
    assert heading == pytest.approx(20.0, abs=1e-6)  # + pan turns the view left (counter-clockwise)
    assert after[2, 0] == pytest.approx(0.0, abs=1e-9)  # the image horizontal stays level
    loop.set_camera_ptz("bay_fwd_port", tilt=10.0)
    loop.tick(1.0)
    raised = -cam_frame(loop, "bay_fwd_port")[:, 2]
    assert math.degrees(math.asin(raised[2]) - math.asin(look1[2])) == pytest.approx(10.0, abs=1e-6)


def test_the_fts_head_camera_follows_the_head_joints(loop: SimLoop) -> None:
    before = cam_frame(loop, "fts_head")
    loop.set_joint_target("fts_head_pan", 0.3)
    loop.tick(2.0)
    after = cam_frame(loop, "fts_head")
    assert math.degrees(math.acos(np.clip(before[:, 2] @ after[:, 2], -1, 1))) > 10.0


@pytest.mark.parametrize(
    ("camera", "args", "error", "fragment"),
    [
        ("bay_aft_port", {"pan": 171.0}, OutOfRangeError,
         "pan 171 deg for bay_aft_port is outside its limits [-170, 170]"),
        ("bay_aft_port", {"tilt": -90.0}, OutOfRangeError, "limits [-80, 80]"),
        ("bay_aft_port", {"pan": 10.0, "fovy": 70.0}, OutOfRangeError, "fovy 70 deg"),
        ("bay_aft_port", {"pan": math.nan}, OutOfRangeError, "finite"),
        ("bay_aft_port", {}, OutOfRangeError, "at least one of pan, tilt, fovy"),
        ("fts_left_wrist", {"pan": 1.0}, UnknownNameError, "'fts_left_wrist' has no pan/tilt/zoom"),
        ("rms_wrist", {"pan": 1.0}, UnknownNameError, "has no pan/tilt/zoom"),
        ("bay_keel", {"pan": 1.0}, UnknownNameError, "unknown camera 'bay_keel'; cameras with pan/tilt/zoom"),
    ],
)
def test_bad_ptz_commands_raise_and_change_nothing(loop: SimLoop, camera: str, args: dict, error: type,
                                                   fragment: str) -> None:
    target = loop.cameras.target.copy()
    with pytest.raises(error, match=fragment.replace("[", r"\[").replace("]", r"\]")):
        loop.set_camera_ptz(camera, **args)
    assert (loop.cameras.target == target).all()
    loop.tick(1.0)
    assert all(v == (0.0, 0.0, 40.0) for c, v in loop.snapshot().ptz.items() if c not in loop.cameras.necks)


def test_a_new_loop_on_the_same_world_starts_at_the_modelled_pointing(world) -> None:
    first = SimLoop(world)
    quat0 = world.model.cam_quat.copy()
    first.set_camera_ptz("rms_elbow", pan=45.0, fovy=10.0)
    first.tick(5.0)
    assert not np.allclose(world.model.cam_quat, quat0)
    world.reset()
    second = SimLoop(world)
    assert np.array_equal(world.model.cam_quat, quat0) and second.snapshot().ptz["rms_elbow"] == (0.0, 0.0, 40.0)


# --- lights ------------------------------------------------------------------------------------------------


def light_id(loop: SimLoop, name: str) -> int:
    return mujoco.mj_name2id(loop.world.model, mujoco.mjtObj.mjOBJ_LIGHT, name)


def test_light_levels_scale_the_model_lights(loop: SimLoop) -> None:
    m, lid = loop.world.model, light_id(loop, "fts_worklight_left")
    full = m.light_diffuse[lid].copy()
    assert loop.snapshot().light_levels == {**dict.fromkeys(FLOODS[:4], 1.0), "bay_flood_aft_port": 0.0,
                                            "bay_flood_aft_stbd": 0.0, **dict.fromkeys(WORKLIGHTS, 1.0)}
    assert loop.set_light("fts_worklight_left", 0.3) == 0.3
    assert m.light_active[lid] and m.light_diffuse[lid] == pytest.approx(0.3 * full)
    loop.set_light("fts_worklight_left", 0.0)
    assert not m.light_active[lid] and loop.snapshot().light_levels["fts_worklight_left"] == 0.0
    loop.set_light("fts_worklight_left", 1.0)
    assert m.light_active[lid] and m.light_diffuse[lid] == pytest.approx(full)


@pytest.mark.parametrize(
    ("light", "level", "error", "fragment"),
    [
        ("sun", 0.0, UnknownNameError, "unknown light 'sun'; switchable lights: bay_flood_fwd_port"),
        ("fts_worklight_left", 1.5, OutOfRangeError, r"outside \[0, 1\]"),
        ("fts_worklight_left", -0.1, OutOfRangeError, r"outside \[0, 1\]"),
        ("fts_worklight_left", math.inf, OutOfRangeError, r"outside \[0, 1\]"),
    ],
)
def test_bad_light_commands_raise_and_change_nothing(loop: SimLoop, light: str, level: float, error: type,
                                                     fragment: str) -> None:
    before = loop.snapshot().light_levels
    active = loop.world.model.light_active.copy()
    with pytest.raises(error, match=fragment):
        loop.set_light(light, level)
    assert loop.snapshot().light_levels == before and (loop.world.model.light_active == active).all()


def test_the_renderer_light_limit_is_never_exceeded(loop: SimLoop) -> None:
    # Sun + 7 operator lights = 8: the renderer's limit. An 8th operator light is refused, naming the rule.
    assert loop.lights.max_on == 7 and loop.lights.fixed == ("sun",)
    loop.set_light("bay_flood_aft_port", 0.3)  # dimmed counts as on
    with pytest.raises(LightBudgetError, match="at most 7 of these lights.*sun is always on.*switch one off"):
        loop.set_light("bay_flood_aft_stbd", 1.0)
    assert not loop.world.model.light_active[light_id(loop, "bay_flood_aft_stbd")]
    loop.set_light("bay_flood_aft_port", 1.0)  # changing the level of a light already on is fine
    loop.set_light("bay_flood_fwd_port", 0.0)
    loop.set_light("bay_flood_aft_stbd", 1.0)
    # Any sequence of commands keeps the active count within the limit (headlight included).
    rng = np.random.default_rng(3)
    names = FLOODS + WORKLIGHTS
    for _ in range(300):
        try:
            loop.set_light(str(rng.choice(names)), float(rng.choice([0.0, 0.3, 1.0])))
        except LightBudgetError:
            pass
        m = loop.world.model
        assert int(m.light_active.sum()) + int(m.vis.headlight.active) <= MAX_RENDER_LIGHTS


# --- rendering ---------------------------------------------------------------------------------------------


def test_frames_have_the_requested_shape(loop: SimLoop, renderer: CameraRenderer) -> None:
    assert set(renderer.cameras) == set(loop.world.cameras)
    for camera in loop.world.cameras:
        img = frame(loop, renderer, camera)
        assert img.shape == (240, 320, 3) and img.dtype == np.uint8 and img.std() > 5, camera
    with pytest.raises(UnknownNameError, match="unknown camera"):
        renderer.render("bay_keel")


def test_rendering_into_a_given_buffer_draws_the_same_image_there(loop: SimLoop, renderer: CameraRenderer) -> None:
    fresh = frame(loop, renderer, "bay_aft_port")
    out = np.zeros((240, 320, 3), dtype=np.uint8)
    assert renderer.render("bay_aft_port", out=out) is out
    assert np.array_equal(out, fresh)
    for bad in (np.zeros((240, 320, 3), dtype=np.float32), np.zeros((120, 160, 3), dtype=np.uint8),
                np.zeros((240, 640, 3), dtype=np.uint8)[:, ::2]):
        before = bad.copy()
        with pytest.raises(ValueError, match=r"out must be a C-contiguous \(240, 320, 3\) uint8 array"):
            renderer.render("bay_aft_port", out=bad)
        assert np.array_equal(bad, before)


def test_worklights_brighten_the_worksite_and_dimming_is_in_between(loop: SimLoop, renderer: CameraRenderer) -> None:
    on = frame(loop, renderer, "fts_head").mean()
    for light in WORKLIGHTS:
        loop.set_light(light, 0.3)
    dim = frame(loop, renderer, "fts_head").mean()
    for light in WORKLIGHTS:
        loop.set_light(light, 0.0)
    off = frame(loop, renderer, "fts_head").mean()
    assert on > dim + 10 and dim > off + 5, (on, dim, off)


def test_every_light_that_is_on_renders_even_at_the_limit(loop: SimLoop, renderer: CameraRenderer) -> None:
    # The last light in model order (fts_worklight_right) is the first MuJoCo drops past 8 lights.
    loop.set_light("bay_flood_aft_port", 1.0)  # sun + 7: the limit
    with_it = frame(loop, renderer, "fts_head").astype(float)
    assert loop.lights.on_count == loop.lights.max_on
    loop.set_light("fts_worklight_right", 0.0)
    without = frame(loop, renderer, "fts_head").astype(float)
    assert np.abs(with_it - without).mean() > 5.0
    assert renderer.dropped_light_frames == 0


def test_a_ptz_pan_and_zoom_change_the_image(loop: SimLoop, renderer: CameraRenderer) -> None:
    home = frame(loop, renderer, "bay_aft_port").astype(float)
    loop.set_camera_ptz("bay_aft_port", pan=30.0)
    loop.tick(2.0)
    panned = frame(loop, renderer, "bay_aft_port").astype(float)
    assert np.abs(home - panned).mean() > 10.0
    loop.set_camera_ptz("bay_aft_port", pan=0.0, fovy=10.0)
    loop.tick(3.0)
    zoomed = frame(loop, renderer, "bay_aft_port").astype(float)
    assert np.abs(home - zoomed).mean() > 10.0


def test_the_head_camera_image_follows_fts_head_pan(loop: SimLoop, renderer: CameraRenderer) -> None:
    home = frame(loop, renderer, "fts_head").astype(float)
    loop.set_joint_target("fts_head_pan", 0.4)
    loop.tick(2.0)
    assert np.abs(home - frame(loop, renderer, "fts_head").astype(float)).mean() > 10.0


def test_a_snapshot_renders_the_scene_as_it_was_not_as_it_is(loop: SimLoop, renderer: CameraRenderer) -> None:
    snap = loop.render_snapshot()
    renderer.load(snap)
    then = renderer.render("fts_head").astype(float)
    loop.set_joint_target("fts_head_pan", -0.4)
    loop.set_light("fts_worklight_left", 0.0)
    loop.tick(2.0)
    renderer.load(snap)  # the physics moved on; the snapshot did not
    assert np.abs(renderer.render("fts_head").astype(float) - then).max() == 0
