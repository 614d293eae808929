"""The damping controller and the analysis behind it.

- damping_controller.py: the one controller every path uses (real time, lockstep, `rig identify`):
  identifier, amplitude gate and switching policy behind `update(t, sample) -> Decision`.
- identifier.py and one module per estimator (zero_crossing, sogi_fll, notch, sine_fit, fft_peak,
  band_energy), amplitude.py, dsp.py: frequency and amplitude of the wheel acceleration.
- policy.py, switching.py, baselines.py: when to switch (the invariant points), and fixed strategies.
- linear.py: the linearised quarter-car (gain curves, invariant points, switching table).

- kernel_cache.py: where numba keeps the compiled kernels (a directory per hash of the sources),
  set here, before any kernel is defined.

Pure signal processing and decision logic: imports no other package of the project.
"""

from . import kernel_cache  # noqa: F401 - before any kernel module: it points numba's cache
