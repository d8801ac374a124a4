"""Wire-protocol peers of the simulator for the HIL dry run (the real service's live adapters
talk to these over the robot's own protocols)."""
