"""Benchmarks, each measured beside the strongest baseline a capable user would pick, in the same run
(`rig bench`, `make bench`): the plant against a compiled LSODA at equal accuracy (plant_lockstep.py,
plant_lsoda.py, plant_reference.py), the closed loop, identifiers against the Cramér–Rao bound, the
real-time loop against a bare loop, the DAQ paths and rings against queues and pipes, and the
dashboard's recording. A tool above `rig`: it imports the project, nothing imports it but `rig bench`.
"""
