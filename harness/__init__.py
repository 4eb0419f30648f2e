"""The harness: it runs, records and replays swarm scenarios.

Rooms, bottom first (``tests/test_layers.py`` holds them to this order):

- ``scenarios``: the bundled scenarios and the evaluation's;
- ``recording``: MCAP writing and reading, the recorder process, inspection, diff, playback,
  process replay, exports and plots;
- ``run``: a run's plan, launch, supervision, clock, radio, faults, firmware, score and rerun;
- ``ground``: ground stations (a scripted GCS, MAVProxy) and the demo;
- ``cli``: the ``swarm`` command.
"""
