"""Messages of bus contract v1 (ARCHITECTURE.md section 4, documented in docs/bus.md).

Units: angles in rad, rates in rad/s, lengths in m, times in s, except camera pan/tilt/zoom, which is in
degrees (operators think of camera angles in degrees). ``sim_time`` is the simulation clock,
``wall_time`` is unix time at publication. Every message is a frozen :class:`msgspec.Struct` (a value:
copy one with ``msgspec.structs.replace``) that :mod:`server.protocol.codec` encodes to and decodes from
JSON; msgspec validates on decode, and the JSON Schemas are generated from these classes
(:mod:`server.protocol.schema`).
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

import msgspec

from server.protocol.keys import ID_PATTERN
from server.protocol.vocabulary import (  # noqa: F401  (re-exported: the contract's names, defined once)
    ARMS,
    FTS_MODES,
    LIGHT_DIM_LEVEL,
    MAX_DISCRETES,
    MINIMASTER_JOINTS,
    MONITORS,
    RMS_MODES,
)

Level = Literal["caution", "warning"]

Int = Annotated[int, msgspec.Meta(ge=-(2**63), le=2**63 - 1)]
"""Every integer of the contract fits 64 bits: a client's 400-digit number is refused on decode, naming the
field, instead of overflowing later in numpy or a C library."""

SourceId = Annotated[str, msgspec.Meta(pattern=f"^{ID_PATTERN}$")]
"""An input sample's ``source`` inside its station (``onscreen``, ``spacemouse``, ``replay``): one key chunk,
like a station id. The full source id is ``<station>/<source>`` (docs/bus.md, "Input ownership")."""


class Message(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """Base of every contract message: a value (frozen) that refuses fields it does not declare on decode
    (the contract says a misspelt field is an error, not something to ignore)."""


def _finite(name: str, *values: float) -> None:
    for v in values:
        if not math.isfinite(v):
            raise ValueError(f"{name} must be finite, got {v!r}")


# --- telemetry -------------------------------------------------------------------------------------


class JointSample(Message, gc=False):
    """One joint's measured position (rad, or m for the gripper slides) and rate."""

    q: float
    qd: float


class Annunciation(Message, gc=False):
    """An active caution-and-warning condition (seed WH-29: dead legends until active)."""

    id: str
    level: Level
    text: str


class PtzSample(Message, gc=False):
    """A pan/tilt/zoom camera's actual pointing, in degrees: pan and tilt are offsets from its modelled
    pointing (pan + turns the view left, tilt + raises it), ``fovy`` is the vertical field of view."""

    pan: float
    tilt: float
    fovy: float


class State(Message):
    """``<prefix>/state``: the robot side's state, published at >= 50 Hz.

    ``cameras`` and ``lights`` came after the first v1 payloads; their defaults keep old payloads decoding.
    """

    seq: Int
    sim_time: float
    wall_time: float
    joints: dict[str, JointSample]
    mode: dict[str, str]
    estop: bool
    cw: tuple[Annunciation, ...] = ()
    authority: str | None = None
    cameras: dict[str, PtzSample] = msgspec.field(default_factory=dict)
    """Actual pointing of every pan/tilt/zoom camera (degrees)."""
    lights: dict[str, float] = msgspec.field(default_factory=dict)
    """Level of every operator-switched light: 0 off, 1 full, in between dimmed."""
    discretes: dict[str, bool] = msgspec.field(default_factory=dict)
    """Backup-switch flags as last merged into a command block (seed WH-28), echoed back."""
    hc: HcState | None = None
    """What the hand controllers fly and how (``hand_controller`` sets it)."""
    poses: dict[str, tuple[float, float, float, float, float, float, float]] = msgspec.field(default_factory=dict)
    """World-frame pose ``(x, y, z, qw, qx, qy, qz)`` of each control point: ``fts_left_tool``,
    ``fts_right_tool``, ``fts_body``, ``rms_end_effector``, the ORUs ``oru`` and ``oru_spare`` (their
    body frames: bottom-face centre, z up); and ``hc_frame``, the point the hand
    controllers act on with the axes their deflections are in. World: x forward, y port, z up (metres)."""
    fly_to: FlyToState | None = None
    """The RMS fly-to target (world frame) and how far along it is, while one is designated."""
    authority_pending: AuthorityPending | None = None
    """A station waiting for command authority from the holder, while one is."""
    link: LinkState | None = None
    """The simulated space-ground link in force (``link`` sets it)."""
    goals: dict[str, FlyToState] = msgspec.field(default_factory=dict)
    """FTS tool goals (``move_tool``, arm in ``auto``), world frame, per arm that has one."""
    grasped: dict[str, str | None] = msgspec.field(default_factory=dict)
    """What each FTS hand holds (``grasp``/``release``): ``oru``, ``oru_spare`` or null."""
    latched: dict[str, str | None] = msgspec.field(default_factory=dict)
    """Where each ORU is latched (``receptacle_target``, ``stow_target``) or null while held or floating."""
    procedure: ProcedureStatus | None = None
    """The procedure being run (or the last one), as the procedure service reports it."""
    shaping: ShapingState | None = None
    """The RMS's command shaping (``shaping`` sets it; seed SS-01..SS-10)."""
    rms_tip: RmsTip | None = None
    """The RMS tip's deflection from its rigid kinematics and its vibration amplitude."""
    clearance: ClearanceState | None = None
    """The closest approaches of the moving parts to the structure, to each other and to keep-out regions, and
    what the clearance rules do about them (docs/bus.md, "Clearance")."""
    inputs: dict[str, InputStatus] = msgspec.field(default_factory=dict)
    """Who drives each input device (``minimaster/left``, ``thc``, ...): one source at a time (docs/bus.md,
    "Input ownership")."""
    wrench: dict[str, Wrench] = msgspec.field(default_factory=dict)
    """Each force/torque sensor's wrench (``fts_left``, ``fts_right``: the FTS wrists; ``rms``: the RMS end
    effector), filtered and tared, in its tool frame (docs/bus.md, "Force and torque")."""
    compliance: dict[str, ComplianceState] = msgspec.field(default_factory=dict)
    """Each FTS arm's compliance (``comply``; a tool move's own)."""
    rms_readout: RmsReadout | None = None
    """The RMS's D&C readouts (seed ES-03, TR-07): its point of resolution's position and attitude, its rates in the
    selected frame, the reach against the envelope (docs/bus.md, "RMS readouts")."""
    # --- command authority by function (docs/bus.md, "Command authority") ---
    authority_functions: dict[str, str | None] = msgspec.field(default_factory=dict)
    """The holder of each authority function (``rms``, ``fts_left``, ``fts_right``, ``cameras``), null while nobody
    holds it. ``authority`` is the station holding all four, else null (also while they are split)."""
    authority_pending_functions: dict[str, AuthorityPending] = msgspec.field(default_factory=dict)
    """The request waiting on each function, for the functions that have one. ``authority_pending`` is the whole
    station's: the first function's, while one station holds all four."""


class RmsTip(Message):
    """``State.rms_tip``: where the flexible booms put the RMS tip against the rigid arm at the same joint
    angles (``deflection``, world axes, m, and its size ``deflection_m``), and ``vibration_m``, the largest
    distance of that deflection from its mean over the last 2 s (the ringing a move leaves; RMS OSCILLATION
    lights above 1 cm with the arm commanded still for 1 s). Zero on a rigid model."""

    deflection: tuple[float, float, float]
    deflection_m: float
    vibration_m: float


class RmsReadout(Message):
    """``State.rms_readout``: the RMS's display-and-control readouts (seed ES-03, TR-07; server/sim/rms_readout.py).

    ``point`` is the point of resolution the RMS's mode resolves about (``rms_end_effector``; ``fts_body`` in
    ``payload``). ``position`` (m) and ``attitude`` (``pitch, yaw, roll``, rad: ``R = Ry(pitch) Rz(yaw) Rx(roll)``,
    the wrist's joint order, TR-02) are the point's in Orbiter axes (world: x forward, y port, z up);
    ``linear_rate`` (m/s) and ``angular_rate`` (rad/s) are in ``frame``, the axes the hand controllers command in
    that mode: ``orbiter`` (every mode but these two), ``end_effector`` or ``payload`` (the point's own axes).
    ``reach_m`` is the point's distance from the shoulder joint, ``envelope_m`` the effective reach envelope (about
    35 ft from the arm base, TR-02, L7513: fly-to refuses a target beyond it); ``payload_kg`` what the end effector
    carries (the FTS and what its hands hold), which the RMS LOAD caution checks the mode's rates against."""

    frame: Literal["orbiter", "end_effector", "payload"]
    point: str
    position: tuple[float, float, float]
    attitude: tuple[float, float, float]
    linear_rate: tuple[float, float, float]
    angular_rate: tuple[float, float, float]
    reach_m: float
    envelope_m: float
    payload_kg: float = 0.0


class ClearancePair(Message, gc=False):
    """One closest approach in ``State.clearance.pairs``: the moving part ``a`` (``rms_booms``, ``rms_wrist``,
    ``fts_body``, ``fts_left``, ``fts_left_hand``, ``fts_right``, ``fts_right_hand``; a hand includes what it
    holds), what it approaches ``b`` (another part, or a class of structure: ``orbiter``, ``payloads``,
    ``keep_out``, ``caution_region``) and ``object``, the body, part or region the closest point of ``b`` lies
    on; the distance (m, negative when they interpenetrate) and the two closest points (world frame). ``level``:
    ``clear`` beyond the rule's caution distance, ``caution`` inside it (the arm is slowed toward it),
    ``warning`` at the rule's stop distance (the arm is stopped toward it); ``rule``: the rule that applies
    (``control.toml`` ``[[clearance.rules]]``), none if no rule covers the pair."""

    a: str
    b: str
    object: str
    distance_m: float
    point_a: tuple[float, float, float]
    point_b: tuple[float, float, float]
    level: Literal["clear", "caution", "warning"] = "clear"
    rule: str | None = None
    caution_m: float | None = None
    stop_m: float | None = None


class ClearanceState(Message):
    """``State.clearance``: the closest pairs, closest first (at most four), the smallest distance of each arm
    (``rms`` for the booms and wrist, ``fts`` for the FTS body, ``fts_left`` and ``fts_right`` for each arm and
    hand) to anything it is checked against, capped at ``range_m``; ``scale``, the factor the rules scale each
    arm's commanded motion toward its nearest obstacle by this period (1 free, 0 stopped); ``inhibit``: the
    CLEARANCE INHIBIT backup switch is on (the rules annunciate but do not slow or stop)."""

    range_m: float
    pairs: tuple[ClearancePair, ...] = ()
    min_m: dict[str, float] = msgspec.field(default_factory=dict)
    scale: dict[str, float] = msgspec.field(default_factory=dict)
    inhibit: bool = False


class Wrench(Message, gc=False):
    """``State.wrench[sensor]``: one 6-axis force/torque sensor, filtered and tared (docs/bus.md, "Force and
    torque"). ``force`` (N) and ``torque`` (N m, about the frame's origin) are what the environment exerts on the
    tool, in the axes of ``Info.force_sensors[sensor].frame`` (the tool frame: z out of the palm along the approach
    axis, so a tool pressed straight on a surface reads negative ``force[2]``). ``level``: ``clear``, ``limit``
    (past the load limit: FORCE LIMIT, the arm stops pushing) or ``overload`` (past the overload level: a
    warning); ``limiting``: the load limiter holds the arm back now (it backs off along the wrench, then holds
    until the push is taken away)."""

    force: tuple[float, float, float]
    torque: tuple[float, float, float]
    level: Literal["clear", "limit", "overload"] = "clear"
    limiting: bool = False


class ForceSensorInfo(Message):
    """``Info.force_sensors[sensor]``: the arm the sensor is on, the site whose axes and origin ``State.wrench``
    is given in, the load limit and the overload level (force N, torque N m; ``control.toml`` ``[force]``), the
    sensor's range (its bar graphs' full scale), the low-pass filter's corner (Hz) and where the numbers come
    from."""

    arm: str
    frame: str
    force_limit_n: float
    torque_limit_nm: float
    force_overload_n: float
    torque_overload_nm: float
    force_range_n: float
    torque_range_nm: float
    filter_hz: float
    source: str = ""


class FeedbackDeviceInfo(Message):
    """``Info.feedback_devices[device]``: how a force-reflecting device renders (``fts/feedback/<device>``): device
    newtons per sensed newton (``force_scale``) and newton-metres per sensed newton-metre (``torque_scale``), the
    largest force and torque it renders (0: it renders none, as an RHC renders no force), and its axes (``body``:
    the FTS body frame; ``hc``: the hand controllers' frame)."""

    force_scale: float
    torque_scale: float
    max_force_n: float
    max_torque_nm: float
    axes: Literal["body", "hc"]


class ComplianceState(Message, gc=False):
    """``State.compliance[arm]`` and the ``comply`` reply, per FTS arm: ``on``, the arm's COMPLY switch (the
    hand controllers and masters fly it compliantly); ``active``, compliance acts now (the switch, or a tool move
    that asked for it); ``stiffness`` (N/m x, y, z then N m/rad about x, y, z) and ``damping`` (N s/m, N m s/rad)
    in the tool frame, those in force now; ``offset``, how far the compliance has moved the tool off its commanded
    pose now (m, then rad), tool frame."""

    on: bool
    active: bool
    stiffness: tuple[float, float, float, float, float, float]
    damping: tuple[float, float, float, float, float, float]
    offset: tuple[float, float, float, float, float, float] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)


class ForceFeedback(Message, gc=False):
    """``<prefix>/feedback/<device>`` (``minimaster/left``, ``minimaster/right``, ``thc``, ``rhc``): the force and
    torque a force-reflecting hand controller should render (seed WH-30, MC-10), at the feedback rate (>= 100 Hz),
    through the link like all telemetry (under delay it arrives late). ``force`` and ``torque`` are the wrench of
    ``sensor`` (the arm the device drives now; null: it drives nothing, zeros) scaled to the device (``scale``
    device newtons per sensed newton, ``torque_scale`` likewise) and clipped to its maximum (``saturated``), in the
    device's own axes (docs/devices.md, "Force reflection"). A THC renders ``force``, an RHC ``torque``, a 6-DOF
    master both."""

    device: str
    seq: Int
    sim_time: float
    wall_time: float
    sensor: str | None
    force: tuple[float, float, float]
    torque: tuple[float, float, float]
    scale: float
    torque_scale: float
    saturated: bool = False


class Region(Message):
    """``Info.regions``: a keep-out (``keep_out``: exclusionary, never entered, seed KR-02) or caution
    (``caution_region``: slowed near, may be entered) region of the scene: ``shape`` ``box`` (``size``: half
    extents x, y, z), ``sphere`` (radius) or ``capsule`` (radius, half length along its z), posed in the world
    frame (``position``, ``quat`` w, x, y, z)."""

    name: str
    kind: Literal["keep_out", "caution_region"]
    shape: Literal["box", "sphere", "capsule"]
    position: tuple[float, float, float]
    quat: tuple[float, float, float, float]
    size: tuple[float, ...]


class ShapingState(Message):
    """``State.shaping`` and the ``shaping`` reply: ``shaper`` (``off``, ``zv``, ``zvd``, ``ei``, ``digital``),
    ``auto`` (the frequency follows the configuration's first-mode estimate), ``freq_hz`` the frequency the
    sequence is designed for, ``zeta`` its design damping, ``option`` where a Cartesian command is shaped
    (``joint``: the joint rates after resolution; ``cartesian``: the command before it; seed SS-10),
    ``duration_s`` how long the sequence delays a move's end, ``impulses`` how many it has, ``mode_hz`` the
    RMS's first-mode estimate where the arm is now (the mode table at its shoulder and elbow pitch: what AUTO
    designs for once the arm is at rest; 0 where not reported)."""

    shaper: str
    auto: bool
    freq_hz: float
    zeta: float
    option: str
    duration_s: float = 0.0
    impulses: Int = 0
    mode_hz: float = 0.0


class ShapingCommand(Message):
    """``shaping``: any subset of the RMS's command shaping; ``auto: true`` makes the frequency follow the
    configuration (``freq_hz`` sets it instead). Refused while the RMS moves (a new sequence mid-move would
    break the cancellation). Direct and backup drive are never shaped."""

    shaper: Literal["off", "zv", "zvd", "ei", "digital"] | None = None
    freq_hz: float | None = None
    auto: bool | None = None
    zeta: float | None = None
    option: Literal["joint", "cartesian"] | None = None
    station: str | None = None


class InputStatus(Message, gc=False):
    """``State.inputs[device]``: the source that owns the device and what the others tried.

    ``source`` is the owner's full id ``<station>/<source>`` (null while the device is idle); ``rate_hz`` its
    sample rate over the last second and ``age_s`` the time since its newest sample (sim seconds; null with no
    owner); ``selected`` the source the authority holder chose with ``input_source`` (null: the first source
    to stream after the device was idle owns it); ``heard`` every source heard on the device in the last
    second with its rate (the candidates of a station's SOURCE choice); ``refused`` the samples refused per
    source since the robot side started (at most 16 sources are named, the rest count under ``other``)."""

    source: str | None = None
    rate_hz: float = 0.0
    age_s: float | None = None
    selected: str | None = None
    heard: dict[str, float] = msgspec.field(default_factory=dict)
    refused: dict[str, Int] = msgspec.field(default_factory=dict)


class ProcedureStatus(Message):
    """``<prefix>/procedure/status`` and ``State.procedure``: ``state`` idle, running, paused, confirm
    (waiting for the operator), manual (an arm taken over; hand it back by restoring its mode), done,
    failed or aborted; ``step`` of ``steps`` (0-based: steps done), the E-move and step titles,
    ``message`` (why it waits or failed), ``progress`` 0..1."""

    name: str = ""
    title: str = ""
    state: str = "idle"
    step: Int = 0
    steps: Int = 0
    emove: str = ""
    step_title: str = ""
    message: str = ""
    progress: float = 0.0


class LinkState(Message):
    """``State.link`` and ``Info.link``: one-way delays and jitter (s), loss probability, video cap (bit/s,
    0 = none); ``in_flight`` counts messages on the link when it was sampled."""

    delay_up_s: float = 0.0
    delay_down_s: float = 0.0
    jitter_s: float = 0.0
    loss: float = 0.0
    video_bps: float = 0.0
    in_flight: Int = 0


class AuthorityPending(Message):
    """``State.authority_pending``: who asks, how (``request`` lapses, ``takeover`` succeeds when the time
    runs out unless the holder denies it), and the seconds left."""

    station: str
    action: Literal["request", "takeover"]
    expires_in_s: float


class HcState(Message):
    """``State.hc``: the arm the hand controllers fly, the FTS rate frame and its camera, the scale."""

    arm: str
    frame: Literal["body", "tool", "camera"]
    camera: str | None
    scale: Literal["coarse", "vernier"]


class FlyToState(Message):
    """``State.fly_to`` and ``State.goals[arm]``: ``flying`` toward the target, ``settling`` on it,
    ``arrived`` within the tolerance (RMS: the 2 in and 1 deg tip accuracy of seed TR-07; FTS tool: 1 mm and
    0.5 deg), ``contact`` (a move with ``until_contact`` stopped on that much contact force), ``stalled``
    (no progress for 10 s: out of reach, at a joint limit or a singularity; the arm holds) or ``blocked`` (a
    clearance rule stopped the motion before its stop distance: ``State.clearance`` names the pair; the arm
    holds)."""

    position: tuple[float, float, float]
    quat: tuple[float, float, float, float]
    status: Literal["flying", "settling", "arrived", "contact", "stalled", "blocked"]


# --- commands (``<prefix>/cmd/<verb>``, a query whose payload is the JSON below) ------------------------


class Estop(Message):
    """``estop``: brake every joint, from any station, in any mode, until ``reset``."""

    station: str | None = None


class Reset(Message):
    """``reset``: clear an emergency stop; every arm stays in hold at its current pose."""

    station: str | None = None


class JointTarget(Message):
    """``joint_target``: move one joint to ``q`` (rad), slewing at the joint's rate limit."""

    joint: str
    q: float
    station: str | None = None

    def __post_init__(self) -> None:
        _finite("q", self.q)


class CameraPtz(Message):
    """``camera_ptz``: absolute pan/tilt (degrees from the modelled pointing) and/or fovy (degrees) targets
    for a pan/tilt/zoom camera; any non-empty subset. The camera slews there at its rates (fts/info ``ptz``)."""

    camera: str
    pan: float | None = None
    tilt: float | None = None
    fovy: float | None = None
    station: str | None = None

    def __post_init__(self) -> None:
        _finite("pan/tilt/fovy", *(v for v in (self.pan, self.tilt, self.fovy) if v is not None))


class LightLevel(Message):
    """``light``: set an operator light's level: 0 off, 1 full, in between dimmed (``LIGHT_DIM_LEVEL``)."""

    light: str
    level: float
    station: str | None = None

    def __post_init__(self) -> None:
        _finite("level", self.level)


VIDEO_REQUEST_MAX_TTL_S = 60.0


class VideoRequest(Message):
    """``video_request``: stream these cameras for ``ttl_s`` seconds (0 < ttl_s <= 60), with or without a
    station routing them; repeat it to keep them streaming (each request can only extend the time)."""

    cameras: tuple[str, ...]
    ttl_s: float = 5.0
    station: str | None = None

    def __post_init__(self) -> None:
        _finite("ttl_s", self.ttl_s)


class Reply(Message):
    """The one reply to every command: ``{"ok": true, ...}`` or ``{"ok": false, "error": why}``."""

    ok: bool
    error: str | None = None
    data: dict[str, Any] = msgspec.field(default_factory=dict)

    def to_data(self) -> dict[str, Any]:
        """Flattens ``data`` into the reply object, as the contract shows it."""
        out: dict[str, Any] = {"ok": self.ok}
        if not self.ok:
            out["error"] = self.error or "refused"
        out.update({k: v for k, v in self.data.items() if k not in ("ok", "error")})
        return out

    @classmethod
    def from_obj(cls, obj: Any) -> Reply:
        """Reads a reply object; anything that is not one becomes an ``ok: false`` reply."""
        if not isinstance(obj, dict) or not isinstance(obj.get("ok"), bool):
            return cls(ok=False, error=f"malformed reply: {obj!r}")
        data = {k: v for k, v in obj.items() if k not in ("ok", "error")}
        if obj["ok"]:
            return cls(ok=True, data=data)
        return cls(ok=False, error=str(obj.get("error") or "refused"), data=data)


# --- hand-controller inputs (``<prefix>/input/<device>``) ------------------------------------------------


class MinimasterInput(Message):
    """``input/minimaster/{left,right}``: one replica mini-master sample (seed WH-25, WH-26)."""

    q: tuple[float, float, float, float, float, float, float]
    freeze: bool = False
    grip: Literal["open", "close"] | None = None
    station: str | None = None
    source: SourceId = "default"


class TranslationInput(Message):
    """``input/thc``: translational hand controller, deflection in [-1, 1] per axis of the selected frame
    (full deflection at coarse scale is ``Info.cartesian[arm].max_linear`` m/s)."""

    v: tuple[float, float, float]
    station: str | None = None
    source: SourceId = "default"


class RotationInput(Message):
    """``input/rhc``: rotational hand controller, deflection in [-1, 1] per axis of the selected frame
    (full deflection at coarse scale is ``Info.cartesian[arm].max_angular`` rad/s)."""

    w: tuple[float, float, float]
    station: str | None = None
    source: SourceId = "default"


class RmsJointInput(Message):
    """``input/rms_joint``: drive one RMS joint at ``rate`` rad/s in ``single_joint`` (through the
    software's rate and acceleration limits), or in its direction at the fixed contingency rate in
    ``direct_drive`` and ``backup_drive`` (seed ES-03)."""

    joint: str
    rate: float
    station: str | None = None
    source: SourceId = "default"


# --- video (``<prefix>/video/<camera>``: payload = JPEG bytes, attachment = this, JSON) -------------------


class VideoFrame(Message):
    """The attachment of one JPEG frame. ``seq`` counts up by one per frame of that camera since the robot
    side started; ``sim_time`` is when the scene was as shown; ``wall_time`` (unix s) when it was sent."""

    seq: Int
    sim_time: float
    camera: str
    width: Int
    height: Int
    wall_time: float = 0.0


# --- station panel state (``<prefix>/station/<id>/panel``) ------------------------------------------------

SwitchState = Literal["unlit", "lit", "latched", "disabled"]


class Switch(Message):
    """One programmable display pushbutton as shown: legend lines (seed WH-22: 16 x 35 LED face) and state."""

    legend: tuple[str, ...]
    state: SwitchState = "unlit"


class PanelState(Message):
    """``station/<id>/panel``: a station's panel, published on change and at least once a second.

    ``monitors`` maps each monitor to the camera it shows (or null); the robot side renders only cameras
    that some station routes.
    """

    station: str
    page: str
    switches: tuple[tuple[Switch, ...], ...]
    monitors: dict[str, str | None]
    master_alarm: bool
    seq: Int = 0
    wall_time: float = 0.0


# --- self-description (``<prefix>/info``) --------------------------------------------------------------


class JointInfo(Message):
    name: str
    group: str
    kind: Literal["hinge", "slide"]
    lower: float
    upper: float
    rate_limit: float


class PtzInfo(Message):
    """Limits (degrees) and slew rates (deg/s) of a pan/tilt/zoom camera; assumptions (robots/*/README.md)."""

    pan: tuple[float, float]
    tilt: tuple[float, float]
    fovy: tuple[float, float]
    pan_rate: float
    tilt_rate: float
    zoom_rate: float
    joints: tuple[str, ...] = ()
    """The neck joints (pan, tilt) that point it (``NECK_CAMERAS``, issue 20); empty for a camera whose own
    orientation pans and tilts."""


class VideoInfo(Message):
    """How the robot side streams video: ``rate_hz`` per routed camera (0: video off), image size, format,
    the cameras that can stream, and the routing timings."""

    rate_hz: float = 0.0
    width: Int = 0
    height: Int = 0
    format: str = "jpeg"
    cameras: tuple[str, ...] = ()
    panel_ttl_s: float = 3.0
    request_max_ttl_s: float = VIDEO_REQUEST_MAX_TTL_S


class CartesianInfo(Message):
    """``Info.cartesian[arm]``: hand-controller scaling. Rates at coarse scale, full deflection; in the
    RMS's loaded modes the ``loaded`` rates apply (from the payload's mass, seed ES-03)."""

    max_linear: float  # m/s
    max_angular: float  # rad/s
    vernier: float
    deadband: float
    stale_after_s: float
    loaded_linear: float | None = None
    loaded_angular: float | None = None


class Info(Message):
    """``<prefix>/info``: what the robot side offers, for clients that discover rather than hard-code."""

    version: str
    contract: Int
    joints: tuple[JointInfo, ...]
    cameras: tuple[str, ...]
    lights: tuple[str, ...]
    modes: dict[str, tuple[str, ...]]
    verbs: tuple[str, ...]
    procedures: tuple[str, ...] = ()
    link: dict[str, float] = msgspec.field(default_factory=dict)
    """The link as at start-up (``State.link`` has it live): delay_up_s, delay_down_s, jitter_s, loss,
    video_bps."""
    state_rate_hz: float = 0.0
    physics_dt: float = 0.0
    ptz: dict[str, PtzInfo] = msgspec.field(default_factory=dict)
    lights_on_max: Int = 0
    """How many of ``lights`` can be on (or dimmed) at once: the renderer shows 8 lights, the sun is one."""
    video: VideoInfo = msgspec.field(default_factory=VideoInfo)
    modes_available: dict[str, tuple[str, ...]] = msgspec.field(default_factory=dict)
    """The subset of ``modes`` this version runs; ``mode`` refuses the rest with a reason."""
    cartesian: dict[str, CartesianInfo] = msgspec.field(default_factory=dict)
    authority: AuthorityInfo | None = None
    sites: dict[str, tuple[float, float, float, float, float, float, float]] = msgspec.field(default_factory=dict)
    """World poses (x, y, z, qw, qx, qy, qz) of the fixed worksite and bay sites (``receptacle_target``,
    ``stow_target``, the bay corners): the frames procedures and ``move_tool`` name."""
    regions: tuple[Region, ...] = ()
    """The scene's keep-out and caution regions (``robots/orbiter_payload_bay/regions.toml``)."""
    force_sensors: dict[str, ForceSensorInfo] = msgspec.field(default_factory=dict)
    """The force/torque sensors: frame, limits, range, filter (``State.wrench``)."""
    feedback_rate_hz: float = 0.0
    """The rate of ``<prefix>/feedback/<device>``, the force reflection to hand controllers."""
    feedback_devices: dict[str, FeedbackDeviceInfo] = msgspec.field(default_factory=dict)
    """Each force-reflecting device's scaling, maxima and axes (``<prefix>/feedback/<device>``)."""


class AuthorityInfo(Message):
    """``Info.authority``: the command-authority rules in force (docs/bus.md, "Command authority")."""

    required: bool
    takeover_timeout_s: float
    request_timeout_s: float
    holder_timeout_s: float
    free_verbs: tuple[str, ...]
    functions: tuple[str, ...] = ()
    """The functions authority is split by: ``rms``, ``fts_left``, ``fts_right``, ``cameras``."""
    rules: dict[str, str] = msgspec.field(default_factory=dict)
    """Per robot-served verb, the functions it needs, in words (``no`` for a free verb)."""


class SetMode(Message):
    """``mode``: change one arm's mode (``fts_left``, ``fts_right`` or ``rms``); bumpless, the arm holds."""

    arm: str
    mode: str
    station: str | None = None


class SetDiscretes(Message):
    """``discretes``: merge a station's backup-switch flags (``"discretes"`` in the payload) and nothing
    else; sent when a backup switch changes. Replies ``{"ok": true, "discretes": {...}}``."""

    station: str | None = None


class PdpPress(Message):
    """``pdp_press``: press a station's PDP, exactly as a click does; answered by that station only. Sent on the
    pressed station's own key (``<prefix>/station/<id>/cmd/pdp_press``): ``station`` may be left out, and the
    station serving the key fills it in; one naming another station is refused."""

    row: Int
    col: Int
    station: str | None = None


class HandController(Message):
    """``hand_controller``: which arm the THC/RHC fly (``fts_left``, ``fts_right``, ``rms``; entering a
    hand-controller mode also selects its arm), the FTS reference frame (``body``, ``tool``, ``camera``
    with ``camera`` naming the viewing camera) and ``coarse`` or ``vernier`` scale. Any subset; replies with
    the whole setting. Moves nothing, so it is allowed during an emergency stop."""

    arm: str | None = None
    frame: str | None = None
    camera: str | None = None
    scale: str | None = None
    station: str | None = None


class InputSourceCommand(Message):
    """``input_source``: which source drives ``devices`` (all input devices when empty): a full source id
    ``<station>/<source>`` (``afd/onscreen``, ``afd/spacemouse``, ``ops/replay``), or null to go back to the
    first-come rule. Only that source's samples are applied to those devices until the selection changes or
    the authority holder does (docs/bus.md, "Input ownership"). Moves nothing, so it is allowed during an
    emergency stop."""

    source: str | None = None
    devices: tuple[str, ...] = ()
    station: str | None = None


class InputSourceReply(Message):
    """``input_source``: every device's selected source after the change (null: first come)."""

    selected: dict[str, str | None]


class AuthorityCommand(Message):
    """``authority``: ``request``, ``release``, ``grant``, ``deny`` or ``takeover`` command authority over
    ``functions`` for ``station`` (docs/bus.md, "Command authority"). Replies ``{"ok": true, "holder", "outcome",
    "pending", "functions", "holders", "pending_functions"}``.
    ``station`` may be left out: the robot side takes the sender from the key (contract v2), and refuses one
    that names another station."""

    action: Literal["request", "release", "grant", "deny", "takeover"]
    station: str | None = None
    functions: tuple[str, ...] | None = None
    """The functions acted on (``rms``, ``fts_left``, ``fts_right``, ``cameras``); left out: all four, the whole
    station."""


class ReplayEvent(Message, gc=False):
    """A place on a replay's timeline the operator can jump to (docs/recording.md, "Replay")."""

    t: float
    """Seconds from the recording's start."""
    kind: Literal["cw", "procedure", "metrics"]
    """``cw``: a caution or warning came on; ``procedure``: a procedure step began or a run ended;
    ``metrics``: the run metrics were written (a run's end)."""
    label: str


class ReplayStatus(Message):
    """Where a replay is: put on ``<prefix>/replay/status`` by the player (5 Hz and on change) and the reply of
    the ``replay`` verb."""

    file: str
    duration_s: float
    position_s: float
    playing: bool
    speed: float
    start_wall_time: float = 0.0
    """Unix seconds of the recording's first message: ``position_s`` after it is the wall time then."""
    events: tuple[ReplayEvent, ...] = ()
    seq: Int = 0
    wall_time: float = 0.0


REPLAY_SPEEDS: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0, 4.0, 8.0)
"""The speeds a replay plays at (issue 18: 0.25x to 8x)."""


class ReplayCommand(Message):
    """The ``replay`` verb: drive a replay's timeline (answered by the player, docs/recording.md)."""

    action: Literal["play", "pause", "seek", "speed", "status"]
    t: float | None = None
    """``seek``: seconds from the recording's start (clamped to it)."""
    speed: float | None = None
    """``speed`` (and optionally ``play``): one of :data:`REPLAY_SPEEDS`."""
    station: str | None = None


class RecordingStatus(Message):
    """What a recorder is doing: put on ``<prefix>/recorder/<id>/status`` once a second and at once when it stops
    or fails (``fts-workstation --record``, ``--foxglove``, ``fts-client record --mcap``; docs/recording.md), so a
    station shows that the session is recorded, or that it no longer is and why."""

    recorder: str
    """The recorder's id: its files' stem (``fts-afd``), or ``foxglove`` for a live server alone."""
    recording: bool
    """A file is being written now."""
    path: str | None = None
    """The file being written, or the last one."""
    files: Int = 0
    bytes: Int = 0
    messages: Int = 0
    dropped: Int = 0
    error: str | None = None
    """Why the recording stopped (a full disk, a directory gone), or None."""
    live_port: Int | None = None
    """The port of its Foxglove WebSocket server on 127.0.0.1, or None."""
    wall_time: float = 0.0


class StepTime(Message, gc=False):
    """How long one procedure step took: from the status that first names it to the next step's, or to the
    run's end (pauses and confirmations inside the step count)."""

    step: Int
    """The step's number, from 1 (``ProcedureStatus.step`` + 1)."""
    emove: str
    title: str
    seconds: float


class ProcedureMetrics(Message):
    """One procedure run: its outcome, its time, the time of each step and its move-and-wait."""

    name: str
    outcome: str
    """``completed`` (the status said ``done``), ``failed``, ``aborted``; or the state it was in (``running``,
    ``paused``, ``confirm``, ``manual``) if it had not ended."""
    seconds: float
    """From the first status that shows it under way to the one that ends it."""
    steps: tuple[StepTime, ...] = ()
    start_wall_time: float = 0.0
    """Unix seconds (log time) of its start."""
    message: str = ""
    """The status's last message (why it failed, say)."""
    move_and_wait_fraction: float | None = None
    """As :attr:`RunMetrics.move_and_wait_fraction`, over the run's own time."""
    wait_s: float = 0.0
    move_s: float = 0.0


class PeakWrench(Message, gc=False):
    """A force/torque sensor's largest reading over the run (the magnitudes of force and torque, each its own
    largest, not necessarily at the same moment)."""

    force_n: float
    torque_nm: float


class RunMetrics(Message):
    """Run metrics computed from the bus stream (``recording.metrics``; docs/recording.md, "Run metrics"): put on
    ``<prefix>/metrics`` into a recording when a procedure run ends and when a file closes."""

    start_wall_time: float
    """Unix seconds (log time) of the first state."""
    end_wall_time: float
    task_time_s: float
    """From the first state to the last."""
    move_and_wait_fraction: float | None
    """The share of the time the controllers were in use (from their first motion to the end of their last)
    spent with every controller at rest or stale: waiting (seed MS-05). None when no controller moved."""
    wait_s: float = 0.0
    move_s: float = 0.0
    limit_time_s: dict[str, float] = msgspec.field(default_factory=dict)
    """Seconds with a rate or joint limit reached, by kind: ``rate`` (a ``rate_limit/<joint>`` caution on),
    ``joint`` (a ``joint_at_limit/<joint>`` warning on)."""
    cw_counts: dict[str, Int] = msgspec.field(default_factory=dict)
    """How many times each caution or warning came on, by its id."""
    cw_kinds: dict[str, Int] = msgspec.field(default_factory=dict)
    """The same onsets by kind: the id's first chunk (``rate_limit``, ``joint_at_limit``, ``proximity``...)."""
    cw_levels: dict[str, Int] = msgspec.field(default_factory=dict)
    """The same onsets by level: ``caution``, ``warning``."""
    min_clearance_m: dict[str, float] = msgspec.field(default_factory=dict)
    """Each arm's closest approach over the run (``State.clearance.min_m``), where the state reports clearance."""
    peak_wrench: dict[str, PeakWrench] = msgspec.field(default_factory=dict)
    procedures: tuple[ProcedureMetrics, ...] = ()
    states: Int = 0
    """How many states the metrics were computed from."""


class CommandLogEntry(Message):
    """``<prefix>/log/cmd``: one command the robot side handled (or an authority event), for every station
    to show and store."""

    seq: Int
    wall_time: float
    sim_time: float
    verb: str
    station: str | None
    args: dict[str, Any] | None
    ok: bool
    error: str | None


class Heartbeat(Message):
    """``<prefix>/station/<id>/alive``: a client holding authority without a panel shows it is alive."""

    station: str
    wall_time: float = 0.0


class LinkCommand(Message):
    """``link``: change the simulated link, any subset (delays 0..10 s, jitter 0..2 s, loss in [0, 1),
    video_bps >= 0). Replies with the whole setting. The command itself travels the old link."""

    delay_up_s: float | None = None
    delay_down_s: float | None = None
    jitter_s: float | None = None
    loss: float | None = None
    video_bps: float | None = None
    station: str | None = None


class ComplianceGains(Message):
    """Stiffness (N/m x, y, z then N m/rad about x, y, z) and damping (N s/m, N m s/rad) of an FTS tool's
    compliance, tool frame; either omitted keeps the arm's configured one (``control.toml`` ``[force.comply]``)."""

    stiffness: tuple[float, float, float, float, float, float] | None = None
    damping: tuple[float, float, float, float, float, float] | None = None


class ComplyCommand(Message):
    """``comply``: the COMPLY switch of an FTS arm (``on``), and optionally its gains. Replies with
    ``State.compliance[arm]``."""

    arm: str
    on: bool
    stiffness: tuple[float, float, float, float, float, float] | None = None
    damping: tuple[float, float, float, float, float, float] | None = None
    station: str | None = None


class TareCommand(Message):
    """``tare``: zero a force/torque sensor (``sensor``), or all of them (null): its reading now becomes its bias
    (taken off every later reading). Moves nothing, so it is allowed during an emergency stop."""

    sensor: str | None = None
    station: str | None = None


class MoveTool(Message):
    """``move_tool``: fly an FTS arm's tool (arm in ``auto``) to a pose given in ``frame``: ``world`` or any
    site of the scene (``receptacle_target``, ``stow_target``, ``fts_body``, ...), rate limited; with
    ``until_contact`` (N) it stops early once that much contact builds up (a seat move). ``quat`` is
    (w, x, y, z). ``State.goals[arm]`` reports progress."""

    arm: str
    position: tuple[float, float, float]
    quat: tuple[float, float, float, float]
    frame: str = "world"
    until_contact: float | None = None
    """N: a guarded move, which stops (status ``contact``) once the wrist sensor's force, tared as the move
    starts, reaches this much."""
    max_speed: float | None = None
    """m/s, below the arm's maximum: a careful insertion."""
    comply: ComplianceGains | None = None
    """Compliance for this move only (an insertion: soft across the axis, so the part finds its seat)."""
    station: str | None = None


class GraspCommand(Message):
    """``grasp``: close ``arm``'s gripper on ``object``'s handle (it must be between the fingers) and hold
    it; ``release``: open the gripper and let go (``object`` ignored)."""

    arm: str
    object: str | None = None
    station: str | None = None


class ProcedureCommand(Message):
    """``procedure``: ``list`` the library (with steps), ``start`` ``name``, ``pause``, ``resume``, ``abort``
    (every arm to hold), ``confirm`` (a confirmation point), ``status``. Served by the procedure service,
    not the robot side's node."""

    action: Literal["list", "start", "pause", "resume", "abort", "confirm", "status"]
    name: str | None = None
    station: str | None = None


class FlyToCommand(Message):
    """``fly_to``: fly the RMS end effector to this world-frame pose (RMS in ``auto_sequence`` only);
    ``quat`` is (w, x, y, z). Rate limited; ``State.fly_to`` reports progress."""

    position: tuple[float, float, float]
    quat: tuple[float, float, float, float]
    station: str | None = None


# --- command replies: the fields beside ``"ok": true`` (server/protocol/verbs.py names each verb's) ------


class EstopReply(Message):
    """``estop`` and ``reset``: whether the emergency stop is latched now."""

    estop: bool


class JointTargetReply(Message):
    """``joint_target``: the joint and its new target (rad, or m for a slide)."""

    joint: str
    q: float


class CameraPtzReply(Message):
    """``camera_ptz``: the camera's whole target, degrees (the axes not sent keep theirs)."""

    camera: str
    pan: float
    tilt: float
    fovy: float


class LightReply(Message):
    """``light``: the light and the level it is at now (0 off, 1 full)."""

    light: str
    level: float


class VideoRequestReply(Message):
    """``video_request``: the cameras granted, for how long (s), at what rate (Hz) and size (px)."""

    cameras: tuple[str, ...]
    ttl_s: float
    rate_hz: float
    width: Int
    height: Int


class DiscretesReply(Message):
    """``discretes``: the backup-switch flags in force after the merge."""

    discretes: dict[str, bool]


class ModeReply(Message):
    """``mode``: the arm and the mode it is in now."""

    arm: str
    mode: str


class HandControllerReply(Message):
    """``hand_controller``: the whole setting after the change (as ``State.hc``)."""

    arm: str
    frame: Literal["body", "tool", "camera"]
    camera: str | None
    scale: Literal["coarse", "vernier"]


class FlyToReply(Message):
    """``fly_to``: the world-frame target position (m) and its status (``flying`` when accepted)."""

    position: tuple[float, float, float]
    status: Literal["flying", "settling", "arrived", "contact", "stalled", "blocked"]


class MoveToolReply(Message):
    """``move_tool``: the arm, the goal position in the world frame (m) and its status."""

    arm: str
    position: tuple[float, float, float]
    status: Literal["flying", "settling", "arrived", "contact", "stalled", "blocked"]


class TareReply(Message):
    """``tare``: the sensors zeroed and each one's bias now (force N then torque N m, sensor frame)."""

    sensors: tuple[str, ...]
    bias: dict[str, tuple[float, float, float, float, float, float]]


class GraspReply(Message):
    """``grasp``: the arm and the object it now holds."""

    arm: str
    object: str


class ReleaseReply(Message):
    """``release``: the arm and what it let go of (null: it held nothing)."""

    arm: str
    released: str | None


class AuthorityReply(Message):
    """``authority``: who holds authority now (``holder``: the station holding all four functions, else null), what
    the action did, and the request still pending, in all and per function."""

    holder: str | None
    outcome: str
    pending: AuthorityPending | None
    functions: dict[str, str] = msgspec.field(default_factory=dict)
    """What the action did to each function it named: ``granted``, ``pending``, ``already held``, ``released``,
    ``released to ID``, ``granted to ID``, ``denied ID``, ``not held``, ``no request``."""
    holders: dict[str, str | None] = msgspec.field(default_factory=dict)
    """Each function's holder after the action."""
    pending_functions: dict[str, AuthorityPending] = msgspec.field(default_factory=dict)
    """The requests still waiting, per function."""


class LinkReply(Message):
    """``link``: the whole link setting in force after the change (s, probability, bit/s)."""

    delay_up_s: float
    delay_down_s: float
    jitter_s: float
    loss: float
    video_bps: float


class ProcedureStepInfo(Message):
    """One step of a listed procedure: its E-move, title, step verb and whether it waits for a confirm."""

    emove: str
    title: str
    verb: str
    confirm: bool


class ProcedureInfo(Message):
    """One procedure of the library, as ``procedure`` ``list`` describes it."""

    name: str
    title: str
    purpose: str
    preconditions: tuple[str, ...]
    steps: tuple[ProcedureStepInfo, ...]


class ProcedureReply(Message):
    """``procedure``: ``status`` (null when none ran yet) for every action but ``list``, which replies with
    the ``procedures`` of the library instead."""

    status: ProcedureStatus | None = None
    procedures: tuple[ProcedureInfo, ...] | None = None


class PdpPressReply(Message):
    """``pdp_press``: the page the pressed station's panel shows after the press."""

    page: str


InputSample = MinimasterInput | TranslationInput | RotationInput | RmsJointInput
"""Any input device's sample (each has ``station`` and ``source``)."""

INPUTS: dict[str, type] = {
    "minimaster/left": MinimasterInput,
    "minimaster/right": MinimasterInput,
    "thc": TranslationInput,
    "rhc": RotationInput,
    "rms_joint": RmsJointInput,
}
"""Input device to sample type; ``server/bridge/verbs.py`` ``INPUT_APPLY`` applies each device's samples
to the sim loop, for the robot side's node and the station's predictor alike. Commands: :mod:`server.protocol.verbs`."""


# --- delay experiments (docs/experiments.md; seed MS-04, MS-05) ---------------------------------------

Rating = Literal["satisfactory", "marginal", "unsatisfactory"]
"""The seed's three qualitative tracking assessments (MS-05): small error, in between, ceased to follow."""

EXPERIMENT_PHASES = ("idle", "ready", "countdown", "running", "settling", "rating", "done")
ExperimentPhase = Literal["idle", "ready", "countdown", "running", "settling", "rating", "done"]


class ExperimentCommand(Message):
    """The ``experiment`` verb, answered by station ``<id>`` itself (docs/experiments.md): what the EXPERIMENT
    page's controls do, for a script or a scripted subject."""

    action: Literal["load", "start", "rate", "abort", "key", "input", "status"]
    protocol: str | None = None
    """``load``: the name of a protocol in the station's library (``experiments/protocols/<name>.toml``)."""
    toml: str | None = None
    """``load``: a protocol's whole TOML text instead of a library name."""
    subject: str | None = None
    """``load``: the subject id (else the protocol's); it names the session's folder."""
    rating: Rating | None = None
    """``rate``: the run just ended."""
    comment: str | None = None
    """``rate``: an optional comment on the run (at most 500 characters)."""
    key: Literal["-", "+"] | None = None
    """``key``: one press of the two-key discrete velocity input (MS-05), one step down or up."""
    value: float | None = None
    """``input``: the on-screen control's deflection, -1..1 of full THC deflection along the task's axis."""
    station: str | None = None

    def __post_init__(self) -> None:
        if self.value is not None:
            _finite("value", self.value)
            if abs(self.value) > 1.0:
                raise ValueError(f"value must be within -1..1, got {self.value}")
        if self.comment is not None and len(self.comment) > 500:
            raise ValueError(f"comment is {len(self.comment)} characters, at most 500")


class ExperimentCondition(Message):
    """One run's condition as the protocol sets it (docs/experiments.md, "Protocol")."""

    condition: Int
    """1-based, in the protocol's ``[[trials]]`` order after repeats (not the randomised order)."""
    attempt: Int
    """1-based within the condition: attempts before the last are the practice runs (MS-05)."""
    attempts: Int
    loop_delay_s: float
    predictor: bool
    filter: bool
    rate_limit: bool
    max_hz: float
    """The target's frequency cap at the end of the run (Hz)."""
    duration_s: float
    input: Literal["thc", "onscreen", "keys"]


class TrackingMetrics(Message):
    """The metrics of one run (MS-05; docs/experiments.md, "Metrics"), over its scored part."""

    rms_error_m: float
    """RMS of tool - target at the same instant."""
    lag_removed_error_m: float
    """RMS of tool(t) - target(t - lag) at the lag that makes it least (0 .. twice the loop delay + 3 s)."""
    lag_s: float
    """That lag: the loop delay plus the operator's own lag, if the tracking is good."""
    move_and_wait_fraction: float | None
    """Time spent waiting (no command) between moves / (waiting + moving); None without a move."""
    wait_s: float
    move_s: float
    limit_s: float
    """Time with the command at full deflection (the controller's limit)."""
    limit_fraction: float
    scored_s: float
    samples: Int


class ExperimentRun(Message):
    """One run of a session, as it ended: its condition, metrics, rating and files."""

    run: Int
    """1-based in the session's (randomised) order."""
    condition: ExperimentCondition
    metrics: TrackingMetrics | None
    """None for a run aborted before it scored anything."""
    rating: Rating | None = None
    comment: str = ""
    kept: bool = False
    """The best attempt of its condition so far (least RMS error): the one the summary counts (MS-05)."""
    aborted: bool = False
    csv: str | None = None
    """The run's trace, a file name in the session's folder."""
    bound_hz: float | None = None
    """The MS-04 stability bound for this loop delay at the session's damping (Hz); None at no delay (no bound)."""
    filter_corner_hz: float | None = None
    """The FILTER's corner for this loop delay (Hz), None at no delay."""
    start_wall_time: float = 0.0
    end_wall_time: float = 0.0


class ExperimentStatus(Message):
    """What station ``<id>``'s experiment is doing: put on ``<prefix>/station/<id>/experiment`` twice a second
    and on each change, and the reply to every ``experiment`` command."""

    station: str
    phase: ExperimentPhase
    protocol: str | None = None
    subject: str | None = None
    session_dir: str | None = None
    run: Int = 0
    """The run under way or next (1-based), 0 before the first."""
    runs: Int = 0
    condition: ExperimentCondition | None = None
    elapsed_s: float = 0.0
    """Into the run under way (running), or left of the countdown (countdown)."""
    command: float = 0.0
    """The task's command now, -1..1 of full deflection (the keys' level or the on-screen control)."""
    message: str = ""
    results: tuple[ExperimentRun, ...] = ()
    """Every run ended so far, in order."""
    wall_time: float = 0.0


class ExperimentSample(Message, gc=False):
    """What the tracking display shows now, put on ``<prefix>/station/<id>/experiment/sample`` at each refresh
    while a run is on: a scripted subject watches this as a person watches the page. Positions are along the
    task's axis, relative to the tool where the run started (m)."""

    station: str
    run: Int
    t: float
    """Seconds since the run started (the station's wall clock)."""
    target_seen_m: float
    """The target as the display shows it: where it was one downlink delay ago (MS-02: nothing shows it sooner)."""
    tool_seen_m: float
    """The tool as the display shows it: delayed telemetry, or the predictor's phantom (MS-07) when on."""
    command: float
    wall_time: float = 0.0


# --- voice and typed commands (docs/voice.md; seed WH-36, EV-04, ER-05) -------------------------------------

SAY_MAX_CHARS = 500
SayState = Literal["echo", "running", "done", "failed", "cancelled"]


class SayCommand(Message):
    """The ``say`` verb, answered by station ``<id>`` itself: one sentence of the command language (``text``), run
    in that station's model exactly as typed on its command line (the same commands, authority and confirmation:
    a motion waits for a second ``say`` of "execute"); or, with ``run`` and no ``text``, how that sentence's run
    is going (a script polls until ``finished``)."""

    text: str | None = None
    run: Int | None = None
    station: str | None = None

    def __post_init__(self) -> None:
        if (self.text is None) == (self.run is None):
            raise ValueError("say takes a text or a run, one of them")
        if self.text is not None and len(self.text) > SAY_MAX_CHARS:
            raise ValueError(f"text is {len(self.text)} characters, at most {SAY_MAX_CHARS}")


class SayReply(Message):
    """``say``: what the station made of the sentence and what it answered so far (``replies`` as the panel log
    writes them, ``spoken`` as a speaker says them, ER-05's style). ``state``: ``echo`` (a motion waits for
    "execute"), ``running``, ``done``, ``failed`` (a command was refused: the last reply says why) or
    ``cancelled``."""

    run: Int
    heard: str
    meaning: str
    state: SayState
    finished: bool
    replies: tuple[str, ...] = ()
    spoken: tuple[str, ...] = ()
    pending: str | None = None
    """The motion waiting for "execute" at this station, if one is."""
