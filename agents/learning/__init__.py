"""What makes a policy: the batched task and its PettingZoo face, CTDE training (MADDPG), imitation,
replay, evaluation, export and the plots of training.
"""
