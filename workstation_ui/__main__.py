"""``python -m workstation_ui``: same as ``fts-workstation``."""

from workstation_ui.cli import main

raise SystemExit(main())
