"""What the emulated autopilots share: hold and land logic, the RC model, the airframe
parameters."""
