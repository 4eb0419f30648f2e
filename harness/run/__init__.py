"""A run of ``swarm run``: the plan and launch of its processes, their supervision, the clock, the
radio medium, faults, real firmware, hosts and workers, the bus intake, scoring, and re-running a
recording.
"""
