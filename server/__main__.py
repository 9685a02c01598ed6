"""``python -m server``: the robot side only (same as ``fts-workstation sim``)."""

from server.app import main

raise SystemExit(main())
