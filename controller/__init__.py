"""Identifier, switching policy, baselines and the linear analysis behind them.

Pure signal processing and decision logic: imports no other package of the project.
"""
