"""The ``swarm`` command line: its parser and subcommands (``main``), and the subcommands that work
on recordings (``recordings``).
"""
