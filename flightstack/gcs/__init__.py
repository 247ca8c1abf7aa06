"""Ground-station side: what a script or a test uses to fly a MAVLink vehicle (the autopilot never imports it)."""
