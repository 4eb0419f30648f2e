"""The companion computer of each vehicle and the learning that makes its policy.

Rooms, bottom first (``tests/test_layers.py`` holds them to this order):

- ``policies``: what an agent flies (built-in controllers, the exported actor run by a compiled
  MLP, the classic baselines, the bundled trained actor); no torch;
- ``scenario``: scenario files, validated whole (the model, its fields, fleets, timeline);
- ``companion``: the agent process (``python -m agents``): its vehicle's MAVLink, the
  neighbours' states on Zenoh, a decision per tick, the safety limits;
- ``learning``: what makes a policy (the batched task, its PettingZoo face, CTDE training,
  imitation, evaluation and export); the only room that uses torch.
"""
