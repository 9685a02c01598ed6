"""The composition root: the ``fts-workstation`` command and the robot side with its procedure service.

It sits above every other package (``server``, ``workstation_ui``, ``procedures``) and is the only one that
imports more than one of them; none of them imports it (tests/test_import_boundaries.py).
"""

import os

# Before mujoco is first imported (any server.bridge or server.sim module does): headless, CPU only.
os.environ.setdefault("MUJOCO_GL", "egl")
