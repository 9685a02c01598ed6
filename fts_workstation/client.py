"""``fts-client``: the contract's own subcommands (``server/protocol/cli.py``) plus those of the layers above it.

``server.protocol`` may not import the layers above it, so the entry point lives here, in the composition root.
Adding a subcommand is one line in :data:`SUBCOMMANDS` (its :class:`~server.protocol.cli.Subcommand` lives with
its layer: ``devices/cli.py`` for ``drive``).
"""

from __future__ import annotations

from devices.cli import DRIVE
from experiments.cli import EXPERIMENT
from fts_workstation.resonance import RESONANCE
from recording.cli_metrics import METRICS
from recording.cli_play import PLAY
from recording.cli_record import RECORD
from server.protocol import cli
from server.protocol.cli import FEEDBACK, Subcommand
from voice.cli import LISTEN, SAY

SUBCOMMANDS: tuple[Subcommand, ...] = (DRIVE, RESONANCE, FEEDBACK, METRICS, PLAY, RECORD, EXPERIMENT, SAY, LISTEN)


def main(argv: list[str] | None = None) -> int:
    return cli.main(argv, extra=SUBCOMMANDS)


if __name__ == "__main__":
    raise SystemExit(main())
