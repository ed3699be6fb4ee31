"""sitl: the project's own software-in-the-loop quadrotor speaking MAVLink like a PX4 autopilot
(or, with the ``ardupilot`` flavour, like ArduCopter: :mod:`sitl.server.flavour`).

Plants (:mod:`sitl.vehicle.dynamics`, :mod:`sitl.vehicle.paper_model`, :mod:`sitl.vehicle.jsbsim_plant`) are pure; the
autopilot emulation and the MAVLink server drive them in real time, the harness in simulated time.
"""

import ni_mav  # noqa: F401,E402  (first: one BLAS thread, set before numpy is imported)
