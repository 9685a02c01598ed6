"""``python -m fts_workstation [sim|station] ...``: same as ``fts-workstation``."""

from fts_workstation.cli import main

raise SystemExit(main())
