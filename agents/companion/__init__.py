"""What runs on a vehicle's companion computer: the agent process, its MAVLink session with the
autopilot, the neighbour table, the safety limits and the command line. Never imports the
learning (an agent loads no torch).
"""
