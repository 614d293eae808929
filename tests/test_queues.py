import queue

from daq.queues import drain


def test_drain_takes_what_waits_in_order_and_never_blocks():
    q = queue.Queue()
    assert list(drain(q)) == []  # an empty queue: nothing, at once
    for i in range(3):
        q.put(i)
    assert list(drain(q)) == [0, 1, 2]
    q.put("later")
    assert list(drain(q)) == ["later"]  # what comes after a drain waits for the next one
