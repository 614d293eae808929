"""What the real-time loop does after its commands are out: Python's cycle collector run on the
loop's ticks (`rig.rt_collector`), and the status's percentiles taken by partial sorting
(`rig.rt_status.percentile_linear`, which must equal np.percentile)."""

from __future__ import annotations

import gc
import weakref

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from rig import rt_collector
from rig.rt_collector import TickCollector
from rig.rt_status import TickRecord, percentile_linear

pytestmark = pytest.mark.timeout(60)


class Cycle:
    def __init__(self):
        self.me = self


@pytest.mark.parametrize("every", [1, 7, 1000])
def test_a_cycle_made_between_ticks_is_collected_on_the_collectors_tick_and_not_before(every):
    was_enabled = gc.isenabled()
    collector = TickCollector(every=every, older_every=3)
    collector.start()
    try:
        assert not gc.isenabled()  # nothing collects by itself during the session
        ref = weakref.ref(Cycle())  # unreachable at once, freed only by the collector
        due = None
        for tick in range(1, 3 * every + 1):
            if ref() is None:
                due = tick
                break
            collector.after_tick()
        first = next(t for t in range(1, every + 1) if t % every == rt_collector.PHASE % every)
        assert due == first + 1, (due, first)  # freed by the after_tick of tick `first`
        assert collector.collections == 1 and collector.report["cycles_collected"] >= 1
    finally:
        collector.stop()
    assert gc.isenabled() == was_enabled and gc.get_freeze_count() == 0


def test_a_cycle_that_outlives_the_young_collections_is_still_freed_in_the_session():
    # a cycle kept alive across several collections is promoted to the oldest generation; it must not
    # wait for the session's end once dropped
    collector = TickCollector(every=1, older_every=2)
    collector.start()
    try:
        keep = Cycle()
        ref = weakref.ref(keep)
        for _ in range(12):  # collections of every generation: it is promoted to the oldest
            collector.after_tick()
        assert ref() is not None
        del keep
        for _ in range(collector.older_every**2):  # one whole round of the generations
            collector.after_tick()
        assert ref() is None
    finally:
        collector.stop()


def test_the_collector_puts_automatic_collection_back_even_if_it_was_off():
    gc.disable()
    try:
        collector = TickCollector()
        collector.start()
        collector.stop()
        assert not gc.isenabled() and gc.get_freeze_count() == 0
    finally:
        gc.enable()


@pytest.mark.parametrize("every, older", [(0, 10), (100, 0)])
def test_intervals_under_one_tick_are_refused(every, older):
    with pytest.raises(ValueError, match="at least 1"):
        TickCollector(every=every, older_every=older)


@given(hnp.arrays(np.float64, st.integers(1, 300),
                  elements=st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)),
       st.floats(0.0, 100.0))
def test_the_status_percentile_is_numpys(x, q):
    expected = float(np.percentile(x, q))
    assert percentile_linear(x.copy(), q) == pytest.approx(expected, rel=1e-12, abs=1e-12)


def test_the_status_percentiles_skip_ticks_without_a_frame_and_are_nan_without_any():
    record = TickRecord(100)
    assert all(np.isnan(v) for v in record.p99_recent())
    for i in range(50):
        record.add(np.nan if i % 2 else 1e-3 * i, 1e-5 * i, 1e-4)
    latency, lateness = record.p99_recent()
    assert latency == pytest.approx(np.percentile(1e-3 * np.arange(0, 50, 2), 99))
    assert lateness == pytest.approx(np.percentile(1e-5 * np.arange(50), 99))


def test_a_ticks_total_cpu_goes_with_its_own_row():
    record = TickRecord(2)
    record.add_cpu(1.0)  # no row yet: nothing to attach it to
    record.add(1e-3, 1e-5, 1e-4)
    record.add_cpu(2e-4)
    record.add(1e-3, 1e-5, 1e-4)
    record.add(1e-3, 1e-5, 1e-4)  # full: this tick has no row ...
    record.add_cpu(9.0)  # ... so its total is not written over the last one's
    assert record.n == 2 and record.cpu[0] == 2e-4 and np.isnan(record.cpu[1])
