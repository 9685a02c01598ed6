"""On-screen replica mini-masters (seed WH-25, WH-26): seven joint angles, freeze and grip per FTS arm.

The station streams each master on ``fts/station/<id>/input/minimaster/<side>`` while its arm is in teleop,
exactly as a device driver would, so the robot side cannot tell the two apart.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from server.protocol import messages as msg
from server.protocol.vocabulary import MASTER_DEVICES
from workstation_ui.model.inputs import ONSCREEN


@dataclass
class MiniMaster:
    arm: str
    q: list[float] = field(default_factory=lambda: [0.0] * 7)
    freeze: bool = False
    grip: str | None = None  # sent once, with the next sample
    synced: bool = False

    @property
    def device(self) -> str:
        return MASTER_DEVICES[self.arm]

    def joint_names(self) -> list[str]:
        return [f"{self.arm}_{j}" for j in msg.MINIMASTER_JOINTS]

    def sync_to(self, state: msg.State) -> bool:
        """Puts the master where the slave is (so engaging needs no re-index); False if joints are missing."""
        try:
            self.q = [state.joints[n].q for n in self.joint_names()]
        except KeyError:
            return False
        self.synced = True
        return True

    def sample(self, station: str) -> msg.MinimasterInput:
        grip, self.grip = self.grip, None
        return msg.MinimasterInput(q=tuple(self.q), freeze=self.freeze, grip=grip,  # type: ignore[arg-type]
                                   station=station, source=ONSCREEN)
