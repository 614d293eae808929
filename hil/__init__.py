"""Hardware in the loop: the simulated rig and the mock hardware that runs the same stack against it.

- plant_kernel.py, plant.py, plant_config.py: the nonlinear quarter-car on the vibrator (numba RK4,
  friction stick/slip located inside a substep) and its configuration.
- profiles.py: kinematic input profiles (sweeps, stepped sines); sensors.py: the sensor chain.
- emulator.py: the mock hardware process (plant against the wall clock, sensor board on a pty,
  damper and vibrator ECUs on a socketcand server: socketcand_server.py, device_models.py);
  device_latency.py: frame-written to command-received latency as the devices see it.

May import `daq` only.
"""
