"""The viewer role until the Rerun dashboard lands: it attaches to the session's rings and consumes
them (counting blocks and losses), so the role, its process and its ring are real and tested."""

from __future__ import annotations

import time

from daq.ring import RingConsumer


def main(ring_names: dict, status, slot: int, stop_event) -> None:
    consumers = {name: RingConsumer(ring) for name, ring in ring_names.items()}
    blocks = 0
    try:
        while not stop_event.is_set():
            for c in consumers.values():
                blocks += len(c.pop())
            status[slot] = blocks
            time.sleep(0.05)  # a viewer's pace: it may fall behind and lose blocks, never the loop
    finally:
        for c in consumers.values():
            c.close()
