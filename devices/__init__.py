"""Device drivers for real hand controllers: Linux joysticks, gamepads and 6-DOF mice through evdev
(``fts-client drive``, docs/devices.md).

Of the first-party code only the contract (``server.protocol``) and ``server.threads`` are used: a driver
reaches the robot through the bus as any other client does. ``mapping`` and ``shaping`` are pure;
``evdev_io`` touches ``/dev/input``; ``driver`` turns device state into input samples and commands;
``cli`` is the ``drive`` subcommand.
"""
