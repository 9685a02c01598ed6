"""The operator workstation: a pure model of the panel's logic and thin viser views over it."""
