"""Per-frame render cost of the scene's cameras (issue 20: the visuals must stay cheap on the CPU renderer).

Renders each named camera of the composed scene at the home pose, 320 x 240 as the robot side does (shadows and
reflections off per frame), with ``mujoco.Renderer`` on Mesa llvmpipe, and prints the median and the 90th
percentile per camera, with the scene's drawn geom count. Run it at two commits to compare visuals:
``python bench/scene_render.py [--frames 60] [--cameras bay_fwd_port,fts_head]``.
"""

from __future__ import annotations

import argparse
import time

import _common  # noqa: F401  (sets MUJOCO_GL and sys.path)
from _common import percentile

import mujoco

import robots
from robots.visuals import is_visual


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--cameras", default="bay_fwd_port,bay_aft_stbd,rms_elbow,fts_head,fts_left_wrist")
    args = parser.parse_args()
    model = robots.load_scene_model()
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, "home"))
    mujoco.mj_forward(model, data)
    drawn = sum(is_visual(model, g) for g in range(model.ngeom))
    print(f"geoms {model.ngeom}, drawn {drawn}, lights {model.nlight}, textures {model.ntex}")
    with mujoco.Renderer(model, height=240, width=320) as renderer:
        for camera in args.cameras.split(","):
            times = []
            for i in range(args.frames + 5):
                t0 = time.perf_counter()
                renderer.update_scene(data, camera=camera)
                renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
                renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
                renderer.render()
                if i >= 5:  # the first frames compile shaders and upload textures
                    times.append(time.perf_counter() - t0)
            print(f"{camera:16s} median {1e3 * percentile(times, 50):5.2f} ms  p90 {1e3 * percentile(times, 90):5.2f} ms")


if __name__ == "__main__":
    main()
