"""Wire-protocol peers of the simulator for the HIL dry run (PX4 over MAVLink, ...)."""
