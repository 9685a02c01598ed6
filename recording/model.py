"""One recorded bus message and the names of the derived topics: the vocabulary the recorder, the reader,
the player and the metrics share."""

from __future__ import annotations

from dataclasses import dataclass

DERIVED_PREFIX = "foxglove"
"""Topics under this first chunk are derived for Foxglove from the bus stream, not bus keys: a player never
puts them back on the bus."""

TF_TOPIC = f"{DERIVED_PREFIX}/tf"
"""``foxglove.FrameTransforms``: every moving body's pose in ``world``, one message per state."""
SCENE_TOPIC = f"{DERIVED_PREFIX}/scene"
"""``foxglove.SceneUpdate``: the scene's geometry, one entity per body in its own frame; once, on change and
at every file's start."""
JOINTS_TOPIC = f"{DERIVED_PREFIX}/joints"
"""``foxglove.JointStates``: every joint's position and velocity, one message per state."""
CW_TOPIC = f"{DERIVED_PREFIX}/cw"
"""``foxglove.Log``: a caution or warning as it comes on (level warning/error) and as it clears (info)."""

VIDEO_FRAME_SUFFIX = "frame"
"""A camera's frames are the channel ``<prefix>/video/<camera>`` (``foxglove.CompressedImage``, the JPEG as
sent) and its attachment the channel ``<prefix>/video/<camera>/frame`` (``VideoFrame`` as JSON), logged just
before the image with the same log time, so the reader can put the bus message back together."""

METRICS_TOPIC_CHUNK = "metrics"
"""``<prefix>/metrics``: the run metrics (``RunMetrics``), written when a procedure run ends and when a file
closes; also the MCAP metadata record :data:`METRICS_METADATA`."""
METRICS_METADATA = "fts.metrics"


@dataclass(frozen=True, slots=True)
class BusMessage:
    """One message as the bus carried it.

    Args:
        log_time_ns: When the recorder heard it (unix ns, the recorder's clock).
        topic: The bus key (``fts/state``) or a derived topic (``foxglove/tf``).
        payload: The bytes put on the bus (JSON, or a camera's JPEG); for a derived topic, the encoded
            Foxglove message.
        attachment: The put's attachment (a video frame's ``VideoFrame`` JSON), or None.
    """

    log_time_ns: int
    topic: str
    payload: bytes
    attachment: bytes | None = None

    @property
    def t(self) -> float:
        """The log time in unix seconds."""
        return self.log_time_ns * 1e-9

    @property
    def derived(self) -> bool:
        return self.topic.split("/", 1)[0] == DERIVED_PREFIX
