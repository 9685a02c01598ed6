"""Recording, replay, the live Foxglove bridge and run metrics, all from the bus stream (docs/recording.md).

Everything here reads and writes the bus contract (:mod:`server.protocol`) and nothing else of the robot side:
a recorder sees what any client on the bus sees, at its end of the link, so ``--record`` works in every role
and ``fts-client record --mcap`` records a remote workstation. The Foxglove messages derived from the state
(transforms, scene, joints) use the scene model's kinematics (:mod:`robots.visuals`), as the station's 3-D
view does.

Modules, bottom up: ``model`` (one recorded bus message, the derived topics), ``channels`` (each bus key's
MCAP channel and the contract's JSON Schema for it), ``reader`` (a recording back as bus messages, a crashed
file too), ``recorder`` (bus to MCAP with rotation, and the live Foxglove WebSocket server), ``foxglove``
(the well-known messages derived from the state), ``metrics`` (run metrics from a message stream),
``player`` (a recording back onto a bus, with its timeline, serving the ``replay`` verb), and one module per
``fts-client`` subcommand: ``cli_record`` (``record --mcap``), ``cli_play`` (``play``), ``cli_metrics``
(``metrics``).
"""
