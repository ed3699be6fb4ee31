"""What the service does only on ArduCopter: its SET_ATTITUDE_TARGET rules, the two
meanings of its thrust field, and the hand-back mode."""
