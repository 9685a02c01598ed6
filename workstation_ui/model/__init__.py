"""Pure workstation logic: no viser, zenoh or mujoco imports (enforced by tests/test_import_boundaries.py).

Nothing is re-exported here: importing any module of the package runs this file first, and a re-export of
``StationModel`` would make every feature module load the whole station (a circle through the package).
"""
