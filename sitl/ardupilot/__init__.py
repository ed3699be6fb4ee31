"""The emulated ArduCopter (4.5 and 4.8): modes, parameters, set-point rules, climb rate."""
