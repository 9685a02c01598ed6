"""Human-in-the-loop delay experiments: the McLaughlin and Staunton tracking task (seed MS-04, MS-05) as a tool a
researcher runs from the station's EXPERIMENT page (docs/experiments.md).

Pure and bus-level: it imports, of the first-party code, only :mod:`server.protocol` (the contract's messages and
the ``fts-client`` subcommand seam), so the station's model runs a session with it, ``bench/delay_tracking.py``
uses its target and metrics, and ``fts-client experiment`` reads a session's folder or plays a scripted subject on
the bus.

Modules, bottom up: ``protocol`` (the TOML protocol file, validated), ``target`` (the target's motion: random peak
amplitudes under a rising frequency cap), ``metrics`` (RMS, lag-removed error, move-and-wait, time at limit),
``bound`` (the MS-04 stability bound and the FILTER's corner), ``files`` (a session's folder: its traces as CSV and
its runs as JSON), ``session`` (a session's runs, in order, and what each leaves), ``subjects`` (scripted operators:
fixed gain and move-and-wait), ``report`` (a session's table and figures), ``cli`` (``fts-client experiment``).
"""
