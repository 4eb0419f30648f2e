"""The identified multirotor model: parameters, exact discretization, the plant, the closed loop,
the compiled kernel that steps it, and the gains tuned on it. Imports no other room of ``vehicles``.
"""
