"""Per-frame render cost of the scene's cameras (issue 20: the visuals must stay cheap on the CPU renderer).

Renders each named camera of the composed scene at the home pose, 320 x 240 as the robot side does (shadows and
reflections off per frame), with ``mujoco.Renderer`` on Mesa llvmpipe, and prints per camera the median and 90th
percentile wall time and the median CPU time of the process (llvmpipe's threads included), with the scene's drawn
geom count. Run it at two commits to compare visuals:
``python bench/scene_render.py [--frames 60] [--cameras bay_fwd_port,fts_head]``.
"""

from __future__ import annotations

import argparse
import time

import _common  # noqa: F401  (sets MUJOCO_GL and sys.path)
import mujoco
from _common import percentile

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
            wall, cpu = [], []
            for i in range(args.frames + 5):
                t0, c0 = time.perf_counter(), time.process_time()
                renderer.update_scene(data, camera=camera)
                renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
                renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
                renderer.render()
                if i >= 5:  # the first frames compile shaders
                    wall.append(time.perf_counter() - t0)
                    cpu.append(time.process_time() - c0)  # all of llvmpipe's threads: steadier on a shared machine
            print(f"{camera:16s} wall median {1e3 * percentile(wall, 50):6.2f} ms"
                  f"  p90 {1e3 * percentile(wall, 90):6.2f}  cpu median {1e3 * percentile(cpu, 50):6.2f} ms")

if __name__ == "__main__":
    main()
