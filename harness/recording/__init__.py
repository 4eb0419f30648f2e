"""Recordings: the MCAP writer and reader, the recorder process, the run's facts, Foxglove schemas,
and the tools that work on a finished recording (info, doctor, diff, playback, process replay,
exports and plots). Imports no other room of ``harness``.
"""
