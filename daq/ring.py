"""Single-producer shared-memory rings of fixed-size sample blocks (RT process -> logger, viewer).

The producer never waits: it writes a block into the next slot and publishes it. A consumer that
falls behind by more than the ring holds loses the oldest blocks and counts them. Each slot carries
the number of the block in it, written before (as "being written") and after the data, so a
consumer detects a block the producer overwrote while it was being copied and counts it as lost
instead of returning torn data.

Python 3.11's SharedMemory registers every attaching process with the resource tracker, which then
warns and may unlink the segment when that process exits: consumers attach without registering.
"""

from __future__ import annotations

import secrets
from dataclasses import dataclass
from multiprocessing import resource_tracker, shared_memory

import numpy as np

MAGIC = 0x52494E47  # "RING"
H_MAGIC, H_BLOCKS, H_ROWS, H_COLS, H_WRITTEN = range(5)
HEADER = 8  # int64 entries
WRITING = -1


@dataclass(frozen=True)
class RingLayout:
    n_blocks: int
    block_rows: int
    n_cols: int

    @property
    def nbytes(self) -> int:
        return 8 * (HEADER + self.n_blocks + self.n_blocks * self.block_rows * self.n_cols)


def _views(buf, layout: RingLayout):
    header = np.ndarray((HEADER,), dtype=np.int64, buffer=buf)
    stamps = np.ndarray((layout.n_blocks,), dtype=np.int64, buffer=buf, offset=8 * HEADER)
    data = np.ndarray((layout.n_blocks, layout.block_rows, layout.n_cols), dtype=np.float64, buffer=buf,
                      offset=8 * (HEADER + layout.n_blocks))
    return header, stamps, data


class RingProducer:
    """Creates the ring; `push` one block of (block_rows, n_cols) float64 at a time."""

    def __init__(self, n_blocks: int, block_rows: int, n_cols: int, name: str | None = None):
        if n_blocks < 2 or block_rows < 1 or n_cols < 1:
            raise ValueError(f"a ring needs >= 2 blocks of >= 1 row and column, got {n_blocks}, {block_rows}, {n_cols}")
        self.layout = RingLayout(n_blocks, block_rows, n_cols)
        self.name = name or f"rig-ring-{secrets.token_hex(6)}"
        self.shm = shared_memory.SharedMemory(name=self.name, create=True, size=self.layout.nbytes)
        self.header, self.stamps, self.data = _views(self.shm.buf, self.layout)
        self.header[:] = 0
        self.stamps[:] = WRITING
        self.header[H_BLOCKS] = n_blocks
        self.header[H_ROWS] = block_rows
        self.header[H_COLS] = n_cols
        self.header[H_MAGIC] = MAGIC  # last: a consumer attaching sees a complete header or none
        # every page of the slots touched now (a first write into a page of a new segment is a fault),
        # and the compiled push loaded now, on scratch arrays: not in the producer's first push
        self.data.fill(0.0)
        from .ring_push import push

        push(np.zeros(HEADER, dtype=np.int64), np.zeros(2, dtype=np.int64),
             np.zeros((2, block_rows, n_cols)), np.zeros((block_rows, n_cols)))
        self._push = push

    @property
    def written(self) -> int:
        return int(self.header[H_WRITTEN])

    def push(self, block: np.ndarray) -> None:
        """One (block_rows, n_cols) float64 block (`ring_push`: loaded at creation for a C-contiguous
        one; any other layout compiles its own on its first push)."""
        self._push(self.header, self.stamps, self.data, block)

    def close(self) -> None:
        """Release and remove the segment (the producer owns it)."""
        del self.header, self.stamps, self.data
        self.shm.close()
        try:
            self.shm.unlink()
        except FileNotFoundError:
            pass

    def __enter__(self) -> RingProducer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _attach(name: str) -> shared_memory.SharedMemory:
    """Attach without registering with the resource tracker: the producer owns the segment, and on
    Python < 3.13 a registered attacher would unlink it (or confuse the tracker it shares with the
    producer when spawned from it) on exit."""
    register = resource_tracker.register
    resource_tracker.register = lambda *args, **kwargs: None
    try:
        return shared_memory.SharedMemory(name=name, create=False)
    finally:
        resource_tracker.register = register


class RingConsumer:
    """Attaches to a ring by name and reads the blocks it has not seen yet."""

    def __init__(self, name: str, start_at_oldest: bool = False):
        self.shm = _attach(name)
        header = np.ndarray((HEADER,), dtype=np.int64, buffer=self.shm.buf)
        if header[H_MAGIC] != MAGIC:
            self.shm.close()
            raise ValueError(f"shared memory {name!r} is not a rig ring")
        self.layout = RingLayout(int(header[H_BLOCKS]), int(header[H_ROWS]), int(header[H_COLS]))
        self.header, self.stamps, self.data = _views(self.shm.buf, self.layout)
        written = int(self.header[H_WRITTEN])
        self.read = max(0, written - self.layout.n_blocks) if start_at_oldest else written
        self.lost = 0

    def available(self) -> int:
        return int(self.header[H_WRITTEN]) - self.read

    def pop(self, max_blocks: int | None = None) -> list[np.ndarray]:
        """Copies of the unread blocks, oldest first; blocks overwritten before being read are counted
        in `lost`."""
        written = int(self.header[H_WRITTEN])
        n = self.layout.n_blocks
        if written - self.read > n:
            self.lost += written - self.read - n
            self.read = written - n
        out = []
        while self.read < written and (max_blocks is None or len(out) < max_blocks):
            slot = self.read % n
            before = int(self.stamps[slot])
            block = self.data[slot].copy()
            after = int(self.stamps[slot])
            if before != self.read or after != self.read:
                self.lost += 1  # the producer lapped us while we copied
            else:
                out.append(block)
            self.read += 1
        return out

    def pop_rows(self) -> np.ndarray:
        """The unread blocks as one array of rows, without the unused rows of partly filled blocks
        (by convention their first column, the time, is NaN)."""
        blocks = self.pop()
        if not blocks:
            return np.empty((0, self.layout.n_cols))
        rows = np.vstack(blocks)
        return rows[np.isfinite(rows[:, 0])]

    def close(self) -> None:
        del self.header, self.stamps, self.data
        self.shm.close()

    def __enter__(self) -> RingConsumer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
