"""The scene's visuals are visuals only (issue 20, "Scene and page"): every body's mass and inertia, every
collision geom and every camera are what they were before the recognisable visuals went in, and every drawn geom
is out of the collision and clearance picture (contype and conaffinity 0, no mass).

``physics_table.json`` was recorded from the composed scene before the visuals changed; regenerate it only for a
deliberate change of the physics: ``.venv/bin/python -m tests.test_robots.test_visual_physics --write``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest

import robots
from robots.visuals import is_visual

TABLE = Path(__file__).with_name("physics_table.json")
VISUAL_GEOM_BUDGET = 170
"""Drawn geoms in the composed scene (98 before issue 20, 162 after): the per-frame cost of every camera image on
the CPU renderer grows with them (``bench/scene_render.py``)."""


def _is_collision(model: mujoco.MjModel, g: int) -> bool:
    return bool(model.geom_contype[g] or model.geom_conaffinity[g])


def physics_table(model: mujoco.MjModel) -> dict[str, Any]:
    """What the physics sees of the model: per body its mass and inertia, per collision geom its shape and place,
    and the cameras' names."""
    bodies = {model.body(b).name: {"mass": float(model.body_mass[b]),
                                   "inertia": model.body_inertia[b].tolist(),
                                   "ipos": model.body_ipos[b].tolist(),
                                   "iquat": model.body_iquat[b].tolist()} for b in range(model.nbody)}
    geoms = {model.geom(g).name or f"geom{g}": {
        "body": model.body(int(model.geom_bodyid[g])).name, "type": int(model.geom_type[g]),
        "size": model.geom_size[g].tolist(), "pos": model.geom_pos[g].tolist(), "quat": model.geom_quat[g].tolist(),
        "contype": int(model.geom_contype[g]), "conaffinity": int(model.geom_conaffinity[g]),
        "friction": model.geom_friction[g].tolist()} for g in range(model.ngeom) if _is_collision(model, g)}
    cameras = [model.camera(c).name for c in range(model.ncam)]
    return {"bodies": bodies, "collision_geoms": geoms, "cameras": cameras}


@pytest.fixture(scope="module")
def scene() -> mujoco.MjModel:
    return robots.load_scene_model()


def test_masses_inertias_collision_geoms_and_cameras_are_unchanged_by_the_visuals(scene) -> None:
    recorded = json.loads(TABLE.read_text())
    now = physics_table(scene)
    assert now["cameras"] == recorded["cameras"]
    assert sorted(now["bodies"]) == sorted(recorded["bodies"])
    for name, body in recorded["bodies"].items():
        for key, value in body.items():
            np.testing.assert_allclose(now["bodies"][name][key], value, rtol=1e-12, atol=1e-12,
                                       err_msg=f"body {name} {key}")
    assert sorted(now["collision_geoms"]) == sorted(recorded["collision_geoms"]), "collision geoms added or removed"
    for name, geom in recorded["collision_geoms"].items():
        for key, value in geom.items():
            if isinstance(value, list):
                np.testing.assert_allclose(now["collision_geoms"][name][key], value, rtol=1e-12, atol=1e-12,
                                           err_msg=f"collision geom {name} {key}")
            else:
                assert now["collision_geoms"][name][key] == value, f"collision geom {name} {key}"


def test_every_drawn_geom_is_visual_only_and_the_count_is_modest(scene) -> None:
    drawn = [g for g in range(scene.ngeom) if is_visual(scene, g)]
    assert not [scene.geom(g).name for g in drawn if _is_collision(scene, g)]
    assert len(drawn) <= VISUAL_GEOM_BUDGET


if __name__ == "__main__" and sys.argv[1:] == ["--write"]:
    TABLE.write_text(json.dumps(physics_table(robots.load_scene_model()), indent=1, sort_keys=True) + "\n")
