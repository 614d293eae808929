"""Composition root: the `rig` command and everything that wires the other packages together.

- cli.py, config.py: the command line and the configuration (TOML with includes and overrides).
- supervisor.py, backends.py: a real-time session's roles and the hardware they run on;
  rt_process.py (read -> update -> write) with tick_clock.py, clock.py, rt_safety.py, stop_sequence.py,
  rt_status.py, rt_shared.py, watchdog_clock.py; logger_role.py: the session file.
- lockstep.py, closed_loop.py, strategies.py, identify.py: offline sessions and the controller they use;
  study.py, robustness.py, soak.py, fuzz.py, warm_up.py: studies, the robustness matrix, long runs,
  fuzzing and `rig compile`.

Nothing imports `rig` but `bench` (the benchmarks drive sessions through it).
"""
