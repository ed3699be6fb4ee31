"""The simulated vehicle: plants (rigid body, JSBSim, the paper's model), sensors and faults."""
