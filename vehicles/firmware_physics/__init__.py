"""Real firmware flying the identified model: ArduPilot SITL's JSON physics, its servo outputs turned
back into the model's inputs (the mixer inverted). Built on the dynamics alone.
"""
