"""Shared-memory ring: in order, across processes, and a slow consumer loses counted blocks."""

from __future__ import annotations

import multiprocessing as mp

import numpy as np
import pytest

from daq.ring import RingConsumer, RingProducer


def block(k, rows=16, cols=4):
    return np.full((rows, cols), float(k))


def test_blocks_arrive_in_order_within_one_process():
    with RingProducer(8, 16, 4) as prod, RingConsumer(prod.name) as cons:
        for k in range(5):
            prod.push(block(k))
        got = cons.pop()
        assert [b[0, 0] for b in got] == [0, 1, 2, 3, 4]
        assert cons.lost == 0 and cons.available() == 0


def test_a_slow_consumer_loses_the_oldest_blocks_and_counts_them():
    with RingProducer(8, 16, 4) as prod, RingConsumer(prod.name) as cons:
        for k in range(30):
            prod.push(block(k))  # the producer never waits
        assert prod.written == 30
        got = cons.pop()
        assert [b[0, 0] for b in got] == list(range(22, 30))
        assert cons.lost == 22


def test_two_consumers_are_independent():
    with RingProducer(4, 2, 2) as prod, RingConsumer(prod.name) as fast, RingConsumer(prod.name) as slow:
        for k in range(3):
            prod.push(block(k, 2, 2))
        assert len(fast.pop()) == 3
        for k in range(3, 10):
            prod.push(block(k, 2, 2))
        assert [b[0, 0] for b in fast.pop()] == list(range(3, 10))[-4:]
        assert fast.lost == 3
        assert [b[0, 0] for b in slow.pop()] == [6, 7, 8, 9] and slow.lost == 6


def test_attaching_to_something_else_fails_cleanly():
    with pytest.raises(FileNotFoundError):
        RingConsumer("rig-ring-does-not-exist")


def _consume(name, n, queue, attached):
    cons = RingConsumer(name)
    attached.set()
    seen = []
    torn = 0
    while len(seen) + cons.lost < n:
        for b in cons.pop():
            if not np.all(b == b[0, 0]):
                torn += 1
            seen.append(int(b[0, 0]))
    queue.put((seen, cons.lost, torn))
    cons.close()


@pytest.mark.timeout(60)
def test_across_processes_every_block_is_whole_and_in_order():
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    attached = ctx.Event()
    n = 20000
    with RingProducer(64, 16, 8) as prod:
        proc = ctx.Process(target=_consume, args=(prod.name, n, queue, attached))
        proc.start()
        try:
            assert attached.wait(timeout=30)  # then stream as fast as possible
            for k in range(n):
                prod.push(np.full((16, 8), float(k)))
            seen, lost, torn = queue.get(timeout=30)
        finally:
            proc.join(timeout=10)
            if proc.is_alive():
                proc.kill()
    assert torn == 0
    assert seen == sorted(seen) and len(set(seen)) == len(seen)
    assert len(seen) + lost == n


def _stopped_consumer(name, queue, attached, resumed):
    cons = RingConsumer(name)
    attached.set()
    resumed.wait(30)  # the test keeps this process frozen (SIGSTOP) meanwhile
    blocks = cons.pop()
    queue.put(([int(b[0, 0]) for b in blocks], cons.lost))
    cons.close()


@pytest.mark.timeout(60)
def test_a_frozen_consumer_never_holds_the_producer_back():
    import os
    import signal

    ctx = mp.get_context("spawn")
    queue, attached, resumed = ctx.Queue(), ctx.Event(), ctx.Event()
    with RingProducer(16, 4, 4) as prod:
        proc = ctx.Process(target=_stopped_consumer, args=(prod.name, queue, attached, resumed))
        proc.start()
        try:
            assert attached.wait(30)
            os.kill(proc.pid, signal.SIGSTOP)
            for k in range(10000):  # would block forever if the producer waited for anyone
                prod.push(np.full((4, 4), float(k)))
            assert prod.written == 10000
            os.kill(proc.pid, signal.SIGCONT)
            resumed.set()
            seen, lost = queue.get(timeout=30)
        finally:
            proc.join(10)
            if proc.is_alive():
                proc.kill()
    assert seen == list(range(10000 - 16, 10000))
    assert lost == 10000 - 16


def test_a_block_of_another_layout_or_type_is_pushed_as_its_values():
    """The compiled push is loaded for a C-contiguous float64 block; a strided or integer block of the
    same shape arrives the same, and a block of another shape is refused."""
    with RingProducer(4, 3, 2) as prod, RingConsumer(prod.name) as cons:
        wide = np.arange(12.0).reshape(3, 4)
        prod.push(wide[:, ::2])  # strided view
        prod.push(np.arange(6).reshape(3, 2))  # int64
        got = cons.pop()
        np.testing.assert_array_equal(got[0], wide[:, ::2])
        np.testing.assert_array_equal(got[1], np.arange(6.0).reshape(3, 2))
        with pytest.raises(ValueError):
            prod.push(np.zeros((2, 2)))
