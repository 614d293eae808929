"""Hardware in the loop: the simulated quarter-car plant, input profiles and (later) the mock hardware.

May import `daq` only.
"""
