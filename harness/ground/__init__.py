"""Ground-station helpers: a scripted pymavlink ground station, MAVProxy driven as a user drives
it, and ``swarm demo``.
"""
