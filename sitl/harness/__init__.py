"""The offline closed loop in simulated time, its scenarios, and the truth log."""
