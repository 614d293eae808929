"""The ring producer's push, compiled: a block into its slot between the slot's two stamps, then the
count of blocks written (the order the consumers rely on: `daq.ring`).

Why compiled: through numpy it was five indexing calls from the interpreter, 6 us at the median and
17 us at the p99 for a (1, 16) block pushed at 1 kHz by a producer that sleeps between pushes (its
caches gone cold), worse at the p99 than an os.write of the same bytes into a pipe. Apart from the
ring module so that only the producer imports numba: the logger and the viewer only read.
"""

from __future__ import annotations

from numba import njit

from .ring import H_WRITTEN, WRITING


@njit(cache=True)
def push(header, stamps, data, block):
    # stamps, data and header may alias as far as the compiler knows (one shared buffer), so it
    # keeps these stores in program order, and x86 keeps them in that order for the other process
    k = header[H_WRITTEN]
    slot = k % data.shape[0]
    stamps[slot] = WRITING
    data[slot] = block
    stamps[slot] = k
    header[H_WRITTEN] = k + 1
