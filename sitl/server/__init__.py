"""The MAVLink side: the server and its links, each autopilot's wire personality (flavour),
command handling, telemetry and stream schedules."""
