"""Composition root: the command line, configuration loading and (later) the supervisor.

Nothing imports `rig`.
"""
