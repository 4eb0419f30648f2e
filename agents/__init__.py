"""The companion computer of each vehicle and the learning that makes its policy.

In flight: ``process`` (one agent process: its vehicle's MAVLink, the neighbours' states on
Zenoh, a decision per tick), ``companion`` (the PX4/ArduPilot arming and offboard sequences),
``policy`` (built-in controllers and the exported actor, run by ``mlp``). For learning: ``env``
(the batched task over the shared vehicle model), ``parallel`` (its PettingZoo face), ``train``
(CTDE: MADDPG with a centralized critic), ``evaluate`` and ``export``.
"""
