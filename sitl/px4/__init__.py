"""The emulated PX4 (v1.13 and v1.15): modes, failsafes, parameters, offboard input."""
