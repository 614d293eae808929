"""Python's cyclic garbage collector, run where the real-time loop chooses, not where it happens to.

Left automatic, the collector runs whenever a generation's allocations outnumber its deallocations
by its threshold (700 for the youngest): inside whichever tick crosses the count, in whichever call
it is making (a status check, a CAN poll), and the older generations scan the whole heap the
process built before the session (numpy, the compiled kernels, cantools' database). Measured in a tick:
a device check that costs 11 us took 186 us on average in the slowest 5 % of ticks.

The loop's own garbage (tuples, floats, small lists) is freed by reference counting as it goes;
only reference cycles need the collector, and the tick makes few. So for the session the heap that
exists before it is frozen out of the collector's view (`gc.freeze`), automatic collection is off,
and the generations are collected once every `every` ticks after the tick's commands have gone
out (the older ones less often), where the collection's time delays no command (the next tick's
lateness shows it if it ever runs long). Everything is put back at the end.
"""

from __future__ import annotations

import gc
import time

# ticks between collections of the youngest generation: the tick makes next to no cycles (none in a
# 12 s session), so a collection finds little, but it still takes up to 60 us; once a second keeps
# it out of the slowest 1 % of ticks
COLLECT_EVERY = 1000
# of those, every OLDER_EVERY-th also collects the middle generation, and every OLDER_EVERY**2-th the
# oldest: a cycle that outlived two collections is promoted there, and is otherwise kept to the end
# (the frozen heap is not scanned, so the oldest generation holds only what the session promoted)
OLDER_EVERY = 10
PHASE = 50  # the tick of each interval it runs on: clear of the status publications (every 100th)


class TickCollector:
    def __init__(self, every: int = COLLECT_EVERY, older_every: int = OLDER_EVERY):
        if every < 1 or older_every < 1:
            raise ValueError("collection intervals are counted in ticks and must be at least 1")
        self.every = every
        self.older_every = older_every
        self.ticks = 0
        self.collections = 0
        self.collected = 0  # objects found unreachable (cycles)
        self.longest_s = 0.0  # the longest collection, for the session's report
        self.was_enabled = gc.isenabled()
        self.active = False

    def start(self) -> None:
        """Collect everything once, freeze what survives, switch automatic collection off."""
        gc.collect()
        gc.freeze()
        gc.disable()
        self.active = True

    def after_tick(self) -> None:
        """Call once a tick, after its commands are out."""
        self.ticks += 1
        if not self.active or self.ticks % self.every != PHASE % self.every:
            return
        i = self.ticks // self.every
        generation = 2 if i % self.older_every**2 == 0 else 1 if i % self.older_every == 0 else 0
        t0 = time.perf_counter()
        self.collected += gc.collect(generation)
        self.longest_s = max(self.longest_s, time.perf_counter() - t0)
        self.collections += 1

    def stop(self) -> None:
        """Automatic collection as it was; the frozen heap back in the collector's view."""
        if self.active:
            self.active = False
            gc.unfreeze()
            if self.was_enabled:
                gc.enable()

    @property
    def report(self) -> dict:
        return {"collections": self.collections, "cycles_collected": self.collected,
                "longest_collection_s": self.longest_s}
