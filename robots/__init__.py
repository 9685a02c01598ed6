"""Robot model data (MJCF + control.toml per robot) and a small loader.

Importing this package must not import MuJoCo (or anything outside the standard library): the
functions that need MuJoCo import it inside their bodies. See robots/README.md for the world frame,
naming and collision conventions, and for how the composed scene is put together.

    >>> import robots
    >>> model = robots.load_scene_model()      # bay + RMS + FTS + worksite, exact names
    >>> spec = robots.load_scene_spec()        # the same, as an editable mujoco.MjSpec
    >>> rms = robots.load_model("spar_srms")   # one robot's own scene.xml
    >>> robots.load_control("nasa_fts")["robot"]["primitive_period_s"]
    0.025
    >>> [r.name for r in robots.load_regions()]    # keep-out and caution regions (regions.toml)
    ['overhead_stay_out', 'stbd_radiator_fwd', ...]
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

if TYPE_CHECKING:  # for annotations only; never imported at run time here
    import mujoco  # noqa: PLC0415  (lazy: importing robots must not import MuJoCo)

__all__ = [
    "REGION_GEOM_PREFIX",
    "REGION_GROUP",
    "ROBOT_NAMES",
    "SCENE_ROBOT",
    "RegionSpec",
    "apply_flex",
    "flex_enabled",
    "flex_joints",
    "load_control",
    "load_model",
    "load_regions",
    "load_scene_model",
    "load_scene_spec",
    "load_spec",
    "robot_dir",
    "scene_path",
]

ROOT = Path(__file__).resolve().parent

ROBOT_NAMES: tuple[str, ...] = ("orbiter_payload_bay", "spar_srms", "nasa_fts")
"""Robot folders, in composition order (the bay holds the RMS, the RMS holds the FTS)."""

SCENE_ROBOT = "orbiter_payload_bay"
"""The folder whose scene.xml is the composed scene."""

_ATTACH_PREFIX = "attach:"


def robot_dir(name: str) -> Path:
    """The folder of robot ``name`` (one of ``ROBOT_NAMES``)."""
    if name not in ROBOT_NAMES:
        raise KeyError(f"unknown robot {name!r}; known robots: {', '.join(ROBOT_NAMES)}")
    return ROOT / name


def scene_path(name: str = SCENE_ROBOT) -> Path:
    """``scene.xml`` of robot ``name``; by default the composed Orbiter scene (see ``load_scene_spec``)."""
    return robot_dir(name) / "scene.xml"


def load_control(name: str) -> dict[str, Any]:
    """The parsed ``control.toml`` of robot ``name``, as plain dicts and lists."""
    with open(robot_dir(name) / "control.toml", "rb") as f:
        return tomllib.load(f)


REGIONS_FILE = "regions.toml"
"""The scene's keep-out and caution regions, in the scene robot's folder (orbiter_payload_bay/README.md)."""

REGION_GEOM_PREFIX = "region_"
"""A region's geom in the compiled scene is named this plus the region's name."""

REGION_GROUP = 4
"""The region geoms' group: MuJoCo's default visualisation draws groups 0-2 only, so no camera feed shows them."""

REGION_KINDS = ("keep_out", "caution_region")
"""Keep-out: exclusionary, never entered; caution: cautionary, slowed near, may be entered (seed KR-02)."""

REGION_SIZES: dict[str, int] = {"box": 3, "sphere": 1, "capsule": 2}
"""How many ``size`` numbers each shape takes: box half extents x, y, z; sphere radius; capsule radius and half
length along its z (MuJoCo's own geom sizes, and ``Info.regions``' in the bus contract)."""

REGION_RGBA: dict[str, tuple[float, float, float, float]] = {
    "keep_out": (0.9, 0.1, 0.1, 0.25),
    "caution_region": (1.0, 0.65, 0.0, 0.25),
}
"""Translucent red for keep-out, amber for caution: for a viewer that shows group 4."""

_REGION_KEYS = frozenset(("name", "kind", "shape", "position", "quat", "size", "why"))
_REGION_NAME = re.compile(r"[a-z][a-z0-9]*(_[a-z0-9]+)*")
_QUAT_TOLERANCE = 0.01
"""How far from unit length a written quaternion may be (rounded decimals) before it is taken for a mistake."""


@dataclass(frozen=True)
class RegionSpec:
    """One keep-out (``keep_out``: never entered, seed KR-02) or caution (``caution_region``: slowed near, may be
    entered) region of the scene, posed in the world frame; ``size`` by ``shape`` (``REGION_SIZES``); ``quat`` is
    w, x, y, z, of unit length; ``why`` is the region's purpose."""

    name: str
    kind: Literal["keep_out", "caution_region"]
    shape: Literal["box", "sphere", "capsule"]
    position: tuple[float, float, float]
    quat: tuple[float, float, float, float]
    size: tuple[float, ...]
    why: str

    @property
    def geom_name(self) -> str:
        """Its geom's name in the compiled scene."""
        return REGION_GEOM_PREFIX + self.name


def regions_path() -> Path:
    """The composed scene's ``regions.toml``."""
    return robot_dir(SCENE_ROBOT) / REGIONS_FILE


def load_regions(path: Path | None = None) -> tuple[RegionSpec, ...]:
    """The keep-out and caution regions of ``path`` (by default the scene's ``regions.toml``; none when that file
    is absent), in file order: ``[[regions]]`` tables with ``name`` (snake_case, unique), ``kind``
    (``keep_out`` | ``caution_region``), ``shape`` (``box`` | ``sphere`` | ``capsule``), ``position`` (x, y, z, m,
    world frame), ``quat`` (w, x, y, z; optional, identity by default; normalised), ``size`` (m, ``REGION_SIZES``)
    and ``why``.

    Raises:
        ValueError: Naming the file, the region and the field: an unknown or missing key, kind or shape, a size
            count that does not fit the shape, a non-finite or non-positive size, a non-finite position, a
            quaternion more than 1 % from unit length, a duplicate name.
    """
    if path is None:
        path = regions_path()
        if not path.exists():
            return ()
    with open(path, "rb") as f:
        try:
            data = tomllib.load(f)
        except tomllib.TOMLDecodeError as e:
            raise ValueError(f"{path}: not valid TOML: {e}") from None
    unknown = sorted(set(data) - {"regions"})
    if unknown:
        raise ValueError(f"{path}: unknown top-level key(s) {unknown}; the file holds [[regions]] tables only")
    tables = data.get("regions", [])
    if not isinstance(tables, list) or not all(isinstance(t, dict) for t in tables):
        raise ValueError(f"{path}: regions must be [[regions]] tables")
    out: list[RegionSpec] = []
    seen: set[str] = set()
    for i, table in enumerate(tables):
        region = _region(table, path, i)
        if region.name in seen:
            raise ValueError(f"{path}: region {region.name!r} (regions[{i}]): duplicate name")
        seen.add(region.name)
        out.append(region)
    return tuple(out)


def _region(table: dict[str, Any], path: Path, index: int) -> RegionSpec:
    """Table ``regions[index]`` of ``path``, validated."""
    name = table.get("name")
    where = f"{path}: region {name!r} (regions[{index}])" if isinstance(name, str) else f"{path}: regions[{index}]"
    unknown = sorted(set(table) - _REGION_KEYS)
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {unknown}; known: {sorted(_REGION_KEYS)}")
    missing = [k for k in ("name", "kind", "shape", "position", "size", "why") if k not in table]
    if missing:
        raise ValueError(f"{where}: missing {missing}")
    if not isinstance(name, str) or not _REGION_NAME.fullmatch(name):
        raise ValueError(f"{where}: name must be snake_case (a-z, 0-9, _), got {name!r}")
    kind, shape, why = table["kind"], table["shape"], table["why"]
    if kind not in REGION_KINDS:
        raise ValueError(f"{where}: unknown kind {kind!r}; known: {', '.join(REGION_KINDS)}")
    if shape not in REGION_SIZES:
        raise ValueError(f"{where}: unknown shape {shape!r}; known: {', '.join(REGION_SIZES)}")
    if not isinstance(why, str) or not why.strip():
        raise ValueError(f"{where}: why must say the region's purpose")
    position = _floats(table["position"], 3, f"{where}: position")
    size = _floats(table["size"], REGION_SIZES[shape], f"{where}: size ({shape})")
    if not all(v > 0.0 for v in size):
        raise ValueError(f"{where}: size must be positive, got {list(size)}")
    quat = _floats(table.get("quat", [1.0, 0.0, 0.0, 0.0]), 4, f"{where}: quat")
    norm = math.sqrt(sum(v * v for v in quat))
    if abs(norm - 1.0) > _QUAT_TOLERANCE:
        raise ValueError(f"{where}: quat must be of unit length (w, x, y, z), got {list(quat)} of length {norm:.4g}")
    quat = tuple(v / norm for v in quat)
    return RegionSpec(name, kind, shape, position, quat, size, why.strip())  # type: ignore[arg-type]


def _floats(value: object, count: int, where: str) -> tuple[float, ...]:
    """``value`` as ``count`` finite floats (a bool is not a number here)."""
    if (not isinstance(value, list) or len(value) != count
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
        raise ValueError(f"{where}: expected {count} number{'s' if count > 1 else ''}, got {value!r}")
    floats = tuple(float(v) for v in value)
    if not all(math.isfinite(v) for v in floats):
        raise ValueError(f"{where}: must be finite, got {list(floats)}")
    return floats


def flex_enabled(name: str) -> bool:
    """Whether robot ``name``'s passive flex joints are in its model: ``[flex] enabled`` of its control.toml
    (False when it has no ``[flex]``)."""
    flex = load_control(name).get("flex", {})
    enabled = flex.get("enabled", bool(flex))
    if not isinstance(enabled, bool):
        raise ValueError(f"{name}/control.toml [flex] enabled: expected true or false, got {enabled!r}")
    return enabled


def flex_joints(name: str) -> dict[str, tuple[float, float]]:
    """(stiffness, damping) of every passive flex joint of robot ``name``, by joint name, from the
    ``[flex.<group>]`` tables of its ``control.toml`` (each: ``joints``, ``stiffness`` N m/rad, ``damping``
    N m s/rad), whether or not they are enabled. Empty for a robot without flex.

    Raises:
        ValueError: Naming the table and field that is missing or out of range, or a joint listed twice.
    """
    out: dict[str, tuple[float, float]] = {}
    for group, table in load_control(name).get("flex", {}).items():
        if group == "enabled":
            continue
        where = f"{name}/control.toml [flex.{group}]"
        if not isinstance(table, dict):
            raise ValueError(f"{where}: expected a table with joints, stiffness and damping")
        try:
            joints, stiffness, damping = table["joints"], float(table["stiffness"]), float(table["damping"])
        except KeyError as e:
            raise ValueError(f"{where}: missing {e.args[0]!r}") from None
        if not stiffness > 0.0:
            raise ValueError(f"{where}: stiffness must be positive, got {stiffness}")
        if not damping >= 0.0:
            raise ValueError(f"{where}: damping must not be negative, got {damping}")
        for joint in joints:
            if joint in out:
                raise ValueError(f"{where}: joint {joint!r} is already in another [flex] table")
            out[str(joint)] = (stiffness, damping)
    return out


def apply_flex(spec: mujoco.MjSpec, names: tuple[str, ...], flex: bool | None = None) -> None:
    """Writes the flex stiffness and damping of robots ``names`` (``flex_joints``) into ``spec``'s joints, or,
    where flex is disabled (``flex=False``, or ``None`` and ``flex_enabled`` false), deletes those joints, so
    their segments are welded into one rigid boom (keyframes lose their entries).

    The MJCF carries no stiffness or damping, so control.toml is the one place they are tuned
    (spar_srms/README.md, "Boom flexibility").

    Raises:
        ValueError: A listed joint is not in ``spec``.
    """
    rigid: list[str] = []
    for name in names:
        enabled = flex_enabled(name) if flex is None else flex
        for joint, (stiffness, damping) in flex_joints(name).items():
            j = spec.joint(joint)
            if j is None:
                raise ValueError(f"{name}/control.toml [flex]: no joint {joint!r} in the scene")
            j.stiffness = [stiffness] + [0.0] * (len(j.stiffness) - 1)
            j.damping = [damping] + [0.0] * (len(j.damping) - 1)
            if not enabled:
                rigid.append(joint)
    if not rigid:
        return
    # Compiled first: MjSpec then takes a deleted joint's entries out of every keyframe itself.
    spec.compile()
    for joint in rigid:
        spec.delete(spec.joint(joint))


def _attach_directives(spec: mujoco.MjSpec) -> list[tuple[str, dict[str, str]]]:
    """``<custom><text name="attach:..." data="key=value ..."/>`` entries of a scene, in file order."""
    out = []
    for text in spec.texts:
        if text.name.startswith(_ATTACH_PREFIX):
            fields = dict(item.split("=", 1) for item in text.data.split())
            out.append((text.name[len(_ATTACH_PREFIX):], fields))
    return out


def _keyframe_values(path: Path, key: str) -> tuple[dict[str, list[float]], dict[str, float]]:
    """Joint qpos (by joint name) and actuator ctrl (by actuator name) of keyframe ``key`` in ``path``."""
    import mujoco  # noqa: PLC0415  (lazy: importing robots must not import MuJoCo)

    model = mujoco.MjModel.from_xml_path(str(path))
    data = mujoco.MjData(model)
    key_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_KEY, key)
    if key_id < 0:
        return {}, {}
    mujoco.mj_resetDataKeyframe(model, data, key_id)
    qpos = {}
    for j in range(model.njnt):
        adr = int(model.jnt_qposadr[j])
        width = {0: 7, 1: 4}.get(int(model.jnt_type[j]), 1)  # free, ball, slide/hinge
        qpos[model.joint(j).name] = [float(v) for v in data.qpos[adr:adr + width]]
    ctrl = {model.actuator(a).name: float(data.ctrl[a]) for a in range(model.nu)}
    return qpos, ctrl


def load_scene_spec(flex: bool | None = None, regions: tuple[RegionSpec, ...] | None = None) -> mujoco.MjSpec:
    """The composed scene (bay + RMS + FTS + worksite) as an editable, uncompiled ``mujoco.MjSpec``.

    ``scene.xml`` attaches the RMS in MJCF. MJCF cannot attach into a body that came from another
    attached model, so each ``attach:<robot>`` custom text in the scene is applied here with
    ``MjSpec``: the named body of the named file goes into the named parent body with the given prefix
    (``fts_``, which with the robot file's unprefixed names gives the exact names), and every scene
    keyframe that the robot's own scene file also defines gets that robot's joint values and servo
    setpoints from it. Each keep-out and caution region (``regions``; by default ``load_regions()``) becomes a
    geom of the worldbody (``_add_regions``).
    """
    import mujoco  # noqa: PLC0415  (lazy: importing robots must not import MuJoCo)

    path = scene_path()
    spec = mujoco.MjSpec.from_file(str(path))
    keyframe_sources: list[Path] = []
    for robot, fields in _attach_directives(spec):
        child = mujoco.MjSpec.from_file(str((path.parent / fields["file"]).resolve()))
        parent = spec.body(fields["parent"])
        root = child.body(fields["body"])
        if parent is None or root is None:
            raise ValueError(f"attach:{robot}: no body {fields['parent']!r} in the scene "
                             f"or {fields['body']!r} in {fields['file']}")
        parent.add_frame().attach_body(root, fields.get("prefix", ""), "")
        if fields.get("keyframes"):
            keyframe_sources.append((path.parent / fields["keyframes"]).resolve())
    _add_grasp_welds(spec)
    _add_regions(spec, load_regions() if regions is None else regions)
    apply_flex(spec, ROBOT_NAMES, flex)
    if keyframe_sources:
        _merge_keyframes(spec, keyframe_sources)
    return spec


_GRASP_PREFIX = "grasp:"


_LATCH_PREFIX = "latch:"


def _add_grasp_welds(spec: mujoco.MjSpec) -> None:
    """Inactive weld equalities: ``grasp/<hand>/<object>`` per ``grasp:`` text's hand and object, and
    ``latch/<site>/<object>`` (the site's body to the object) per ``latch:`` text's site and object."""
    import mujoco  # noqa: PLC0415  (lazy: importing robots must not import MuJoCo)

    def weld(name: str, body1: str, body2: str) -> None:
        if spec.body(body1) is None or spec.body(body2) is None:
            raise ValueError(f"{name}: no body {body1!r} or {body2!r} in the scene")
        eq = spec.add_equality()
        eq.name = name
        eq.type = mujoco.mjtEq.mjEQ_WELD
        eq.objtype = mujoco.mjtObj.mjOBJ_BODY
        eq.name1 = body1
        eq.name2 = body2
        eq.active = False

    for text in spec.texts:
        fields = dict(item.split("=", 1) for item in text.data.split()) if ":" in text.name else {}
        if text.name.startswith(_GRASP_PREFIX):
            for hand in fields["hands"].split(","):
                for obj in fields["objects"].split(","):
                    weld(f"grasp/{hand}/{obj}", hand, obj)
        elif text.name.startswith(_LATCH_PREFIX):
            for site_name in fields["sites"].split(","):
                site = spec.site(site_name)
                if site is None:
                    raise ValueError(f"{text.name}: no site {site_name!r} in the scene")
                for obj in fields["objects"].split(","):
                    weld(f"latch/{site_name}/{obj}", site.parent.name, obj)


def _add_regions(spec: mujoco.MjSpec, regions: tuple[RegionSpec, ...]) -> None:
    """A worldbody geom per region, named ``region_<name>``, so MuJoCo's distance queries (``mj_geomDistance``)
    measure a region as they measure structure. It never takes part in contacts (contype and conaffinity 0: the
    arm is kept out by the clearance rules, not pushed out by the physics), weighs nothing, and is in group 4, which
    the camera feeds do not draw."""
    import mujoco  # noqa: PLC0415  (lazy: importing robots must not import MuJoCo)

    types = {"box": mujoco.mjtGeom.mjGEOM_BOX, "sphere": mujoco.mjtGeom.mjGEOM_SPHERE,
             "capsule": mujoco.mjtGeom.mjGEOM_CAPSULE}
    for region in regions:
        geom = spec.worldbody.add_geom()
        geom.name = region.geom_name
        geom.type = types[region.shape]
        geom.size = [*region.size, *[0.0] * (3 - len(region.size))]
        geom.pos = list(region.position)
        geom.quat = list(region.quat)
        geom.contype = 0
        geom.conaffinity = 0
        geom.group = REGION_GROUP
        geom.density = 0.0
        geom.rgba = list(REGION_RGBA[region.kind])


def _merge_keyframes(spec: mujoco.MjSpec, sources: list[Path]) -> None:
    """Writes the attached robots' own keyframe values into the composed scene's keyframes of that name."""
    import mujoco  # noqa: PLC0415  (lazy: importing robots must not import MuJoCo)

    model = spec.compile()  # addresses of every joint and actuator in the composed model
    for key in spec.keys:
        qpos = list(key.qpos) if len(key.qpos) == model.nq else [float(v) for v in model.qpos0]
        ctrl = list(key.ctrl) if len(key.ctrl) == model.nu else [0.0] * model.nu
        for source in sources:
            joint_values, ctrl_values = _keyframe_values(source, key.name)
            for name, values in joint_values.items():
                j = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
                if j >= 0:
                    adr = int(model.jnt_qposadr[j])
                    qpos[adr:adr + len(values)] = values
            for name, value in ctrl_values.items():
                a = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_ACTUATOR, name)
                if a >= 0:
                    ctrl[a] = value
        key.qpos = qpos
        key.ctrl = ctrl


def load_scene_model(flex: bool | None = None, regions: tuple[RegionSpec, ...] | None = None) -> mujoco.MjModel:
    """The composed scene, compiled. Equivalent to ``load_scene_spec(flex, regions).compile()``."""
    return load_scene_spec(flex, regions).compile()


def load_spec(name: str, flex: bool | None = None) -> mujoco.MjSpec:
    """``scene.xml`` of robot ``name`` as an ``MjSpec`` with its flex applied (``apply_flex``); for the bay,
    the composed scene."""
    if name == SCENE_ROBOT:
        return load_scene_spec(flex)
    import mujoco  # noqa: PLC0415  (lazy: importing robots must not import MuJoCo)

    spec = mujoco.MjSpec.from_file(str(scene_path(name)))
    apply_flex(spec, (name,), flex)
    return spec


def load_model(name: str, flex: bool | None = None) -> mujoco.MjModel:
    """``scene.xml`` of robot ``name``, compiled with its flex applied; for the bay, the composed scene."""
    return load_spec(name, flex).compile()
