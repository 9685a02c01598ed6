"""Lints the robots/ folders: files present, control.toml consistent with the MJCF, sources recorded.

Menagerie-style (mujoco_menagerie/test/model_dir_test.py). control.toml is the one source of truth the
server reads for servo gains and limits, so it must agree exactly with the actuators in the MJCF.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import mujoco
import pytest

import robots
from server.sim.config import RATE_COMMAND_LIMIT

REPO = Path(robots.__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def scene() -> mujoco.MjModel:
    return robots.load_scene_model()


@pytest.fixture(scope="module")
def models(scene: mujoco.MjModel) -> dict[str, mujoco.MjModel]:
    """Each robot's own scene; for the bay, the composed scene."""
    return {name: scene if name == robots.SCENE_ROBOT else robots.load_model(name)
            for name in robots.ROBOT_NAMES}


def _id(model: mujoco.MjModel, obj: mujoco.mjtObj, name: str) -> int:
    return mujoco.mj_name2id(model, obj, name)


@pytest.mark.parametrize("name", robots.ROBOT_NAMES)
def test_folder_has_its_files(name: str) -> None:
    folder = robots.robot_dir(name)
    control = robots.load_control(name)
    for file in (control["robot"]["model"], control["robot"]["scene"], "control.toml", "README.md"):
        assert (folder / file).is_file(), f"{name}/{file} is missing"
    assert not list(folder.rglob("*.stl")) and not list(folder.rglob("*.obj")), "primitives only, no meshes"


@pytest.mark.parametrize("name", robots.ROBOT_NAMES)
def test_control_toml_matches_the_model(name: str, models: dict[str, mujoco.MjModel],
                                        scene: mujoco.MjModel) -> None:
    control = robots.load_control(name)
    assert control["robot"]["primitive_period_s"] > 0
    for model in {id(m): m for m in (models[name], scene)}.values():  # own scene and the composed one
        assert _id(model, mujoco.mjtObj.mjOBJ_KEY, control["robot"]["keyframe"]) >= 0
        for joint in control.get("joints", []):
            jid = _id(model, mujoco.mjtObj.mjOBJ_JOINT, joint["name"])
            aid = _id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, joint["name"])
            assert jid >= 0, f"joint {joint['name']} is not in the model"
            assert aid >= 0, f"no actuator named like joint {joint['name']}"
            assert model.actuator_trnid[aid, 0] == jid
            if joint.get("servo", "position") == "rate":
                # A velocity actuator (the tach loop): gain kv, bias (0, 0, -kv); its ctrl is a rate within the
                # motor's command limit. kp is the sim's hold loop (server/sim/servo.py), not in the model.
                assert model.actuator_gainprm[aid, 0] == pytest.approx(joint["kv"], rel=1e-12)
                assert model.actuator_biasprm[aid, 1] == 0.0
                assert model.actuator_ctrllimited[aid]
                limit = RATE_COMMAND_LIMIT * joint["rate_limit"]
                assert list(model.actuator_ctrlrange[aid]) == pytest.approx([-limit, limit], rel=1e-12)
            else:
                assert model.actuator_gainprm[aid, 0] == pytest.approx(joint["kp"], rel=1e-12)
                assert model.actuator_biasprm[aid, 1] == pytest.approx(-joint["kp"], rel=1e-12)
                assert model.actuator_ctrllimited[aid]
                assert list(model.actuator_ctrlrange[aid]) == pytest.approx(list(model.jnt_range[jid]), rel=1e-12)
            assert model.actuator_biasprm[aid, 2] == pytest.approx(-joint["kv"], rel=1e-12)
            assert model.actuator_forcelimited[aid]
            assert list(model.actuator_forcerange[aid]) == pytest.approx(
                [-joint["torque_limit"], joint["torque_limit"]], rel=1e-12)
            assert model.dof_armature[model.jnt_dofadr[jid]] > 0
            assert joint["rate_limit"] > 0
            assert joint.get("rate_limit_loaded", joint["rate_limit"]) <= joint["rate_limit"]
        for site in control.get("sites", {}).values():
            assert _id(model, mujoco.mjtObj.mjOBJ_SITE, site) >= 0, f"site {site}"
        for camera in control.get("cameras", {}).get("names", []):
            assert _id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera) >= 0, f"camera {camera}"
        for light in control.get("lights", {}).get("names", []):
            assert _id(model, mujoco.mjtObj.mjOBJ_LIGHT, light) >= 0, f"light {light}"


def test_every_actuator_has_a_control_entry(scene: mujoco.MjModel) -> None:
    listed = [j["name"] for name in robots.ROBOT_NAMES for j in robots.load_control(name).get("joints", [])]
    assert len(listed) == len(set(listed))
    assert sorted(listed) == sorted(scene.actuator(a).name for a in range(scene.nu))
    # Tables are in kinematic (qpos) order within each robot.
    for name in robots.ROBOT_NAMES:
        joints = [j["name"] for j in robots.load_control(name).get("joints", [])]
        adrs = [scene.jnt_qposadr[_id(scene, mujoco.mjtObj.mjOBJ_JOINT, j)] for j in joints]
        assert adrs == sorted(adrs), name


def test_geoms_are_visual_or_collision(scene: mujoco.MjModel) -> None:
    for g in range(scene.ngeom):
        name = scene.geom(g).name
        inert = scene.geom_contype[g] == 0 and scene.geom_conaffinity[g] == 0
        visual = scene.geom_group[g] == 2 and inert
        collision = scene.geom_group[g] == 3 and (scene.geom_contype[g] or scene.geom_conaffinity[g])
        region = scene.geom_group[g] == robots.REGION_GROUP and inert and name.startswith(robots.REGION_GEOM_PREFIX)
        assert visual or collision or region, \
            f"geom {name!r} is neither class visual (group 2), collision (group 3) nor a region (group 4)"


@pytest.mark.parametrize("name", robots.ROBOT_NAMES)
def test_readme_records_sources(name: str) -> None:
    text = (robots.robot_dir(name) / "README.md").read_text()
    assert re.search(r"^#+ Sources", text, re.MULTILINE), "README needs a 'Sources' section"
    assert "assumption" in text.lower()
    assert re.search(r"\b[A-Z]{2}-\d\d\b", text), "cite seed items by ID (e.g. TR-02)"


def test_top_readme_documents_the_conventions() -> None:
    text = (REPO / "robots" / "README.md").read_text().lower()
    for topic in ("world frame", "composition", "collision", "load_scene_model"):
        assert topic in text, topic


def test_importing_robots_does_not_import_mujoco() -> None:
    code = "import sys, robots; robots.ROBOT_NAMES; robots.load_control('spar_srms'); " \
           "sys.exit(1 if 'mujoco' in sys.modules or 'numpy' in sys.modules else 0)"
    assert subprocess.run([sys.executable, "-c", code], cwd=REPO, check=False).returncode == 0


def test_unknown_robot_is_a_clear_error() -> None:
    with pytest.raises(KeyError, match="known robots"):
        robots.robot_dir("canadarm2")
