"""The station's store of every command the robot side handled (``fts/log/cmd``), one JSON line each.

Seed WH-31: a cooperative station must "display them, act on them, or at least store them". The station
shows the other stations' commands in its command log; with ``--log-dir`` it also keeps all of them, its
own included, exactly as they came off the bus (``msg.CommandLogEntry``), so a session can be read back
after the fact.
"""

from __future__ import annotations

import time
from pathlib import Path

from server.protocol import codec
from server.protocol import messages as msg
from server.protocol.keys import check_chunk


class CommandLogFile:
    """Appends entries to ``<folder>/cmdlog-<station>-<UTC start time>.jsonl``.

    One file per run: the robot side's ``seq`` starts again at 1 when it restarts, and a file per run keeps
    a restart from reading as a jump back in time.

    Args:
        folder: Created if missing.
        station: This station's id (in the file name).
    """

    def __init__(self, folder: Path | str, station: str) -> None:
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        self.path = folder / f"cmdlog-{check_chunk(station, 'station id')}-{stamp}.jsonl"
        # Line buffered: each entry reaches the file when it is written, so a crash loses none.
        self._file = self.path.open("a", encoding="utf-8", buffering=1)
        self.written = 0

    def write(self, entry: msg.CommandLogEntry) -> None:
        self._file.write(codec.encode(entry).decode("utf-8") + "\n")
        self.written += 1

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        self._file.close()
