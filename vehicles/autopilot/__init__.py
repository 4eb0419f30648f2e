"""The emulated firmware: flight logic, modes and personas (PX4, ArduPilot), commands, setpoints,
parameters, missions, geofence, failsafes, telemetry and MAVFTP. Built on the dynamics and the
MAVLink transport.
"""
