"""Real-time scheduling for a process that must keep its deadlines: the service's loop, and on mock
hardware the emulator standing in for devices that never pause."""

from __future__ import annotations

import os


def try_realtime(priority: int, cpu: int = -1) -> list[str]:
    """SCHED_FIFO at `priority` and pinning to `cpu` where permitted; returns warnings for what was not."""
    warnings = []
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except (PermissionError, OSError, AttributeError) as exc:
            warnings.append(f"SCHED_FIFO priority {priority} not permitted ({exc}); running with normal scheduling")
    if cpu >= 0:
        try:
            os.sched_setaffinity(0, {cpu})
        except (OSError, AttributeError, ValueError) as exc:
            warnings.append(f"cannot pin to CPU {cpu} ({exc}); running on any CPU")
    return warnings
