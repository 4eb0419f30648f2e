"""What every process of a run agrees on, and nothing else: the bottom of the house.

- ``errors``: the one exception hierarchy;
- ``units``: the time unit (integer nanoseconds of simulated time);
- ``bus``: the Zenoh key layout, sessions, stamped publishing and inboxes;
- ``messages``: the wire messages, their JSON schemas, canonical JSON and the MCAP constants;
- ``lifecycle``: what a child process does to live and die with its launcher;
- ``portable``: math that gives the same bits on every x86-64 CPU;
- ``observation``: what an agent observes and the layout of its feature vector.

It imports none of ``vehicles``, ``agents`` or ``harness``; they import it (``tests/test_layers.py``).
"""

__version__ = "0.1.0"
