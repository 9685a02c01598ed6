"""Robot side of the FTS Orbiter Workstation: the sim core, the bus contract and the bridge between them."""
