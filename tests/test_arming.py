"""Arming judges the board's rate by the board's own clock, not by when its frames arrived: a board
at the wrong rate is refused, a board whose frames were held up on the host (a starved mock, a slow
link) and then came in a burst is not. Drives `RealTimeLoop.arm` with a scripted board."""

from __future__ import annotations

import dataclasses
import time
from types import SimpleNamespace

import numpy as np
import pytest

from daq.devices import SampleBlock
from rig import rt_process
from rig.config import load_config
from rig.rt_safety import Fault

from .conftest import CONFIGS

pytestmark = pytest.mark.timeout(60)
ARM_S = 0.4


class ScriptedBoard:
    """Frames numbered and stamped at `rate_hz` by the board's clock from the first read, each
    delivered `held_s` late (a board starved for that long at the start, its backlog still queued
    when arming ends)."""

    def __init__(self, rate_hz: float, held_s: float = 0.0, sends: bool = True):
        self.rate_hz, self.held_s, self.sends = rate_hz, held_s, sends
        self.decoder = SimpleNamespace(counters=SimpleNamespace(frames=0))
        self.t0 = None
        self.sent = 0

    def read(self, timeout_s: float) -> SampleBlock:
        now = time.monotonic()
        self.t0 = self.t0 if self.t0 is not None else now
        time.sleep(min(timeout_s, 0.002))
        due = int(max(0.0, time.monotonic() - self.t0 - self.held_s) * self.rate_hz) if self.sends else 0
        n = due - self.sent
        seq = np.arange(self.sent, self.sent + n, dtype=np.uint32)
        self.sent += n
        self.decoder.counters.frames += n
        values = 1e-3 * np.random.default_rng(n).standard_normal((n, 6))
        return SampleBlock(seq / self.rate_hz, seq, values, time.monotonic())


class ScriptedBackend:
    def __init__(self, board: ScriptedBoard):
        self.board = board
        self.can = SimpleNamespace(status_age_s=lambda name: 0.0)

    def read(self, timeout_s: float = 0.0) -> SampleBlock:
        return self.board.read(timeout_s)

    def open(self) -> None:
        pass

    def start(self) -> None:
        pass


def arm_with(board: ScriptedBoard) -> list[tuple]:
    config = load_config(CONFIGS / "mock.toml")
    config = dataclasses.replace(config, run=dataclasses.replace(config.run, arm_s=ARM_S))
    events = []
    loop = rt_process.RealTimeLoop.__new__(rt_process.RealTimeLoop)
    loop.config, loop.fs, loop.t_start = config, config.session.sample_rate_hz, 0.0
    loop.status = np.zeros(64)
    loop.events = SimpleNamespace(put_nowait=events.append)
    loop.controller = SimpleNamespace(warm_up=lambda: None)
    loop.backend = ScriptedBackend(board)
    loop.arm()
    return events


def test_a_board_held_up_on_the_host_then_caught_up_arms_with_a_warning():
    events = arm_with(ScriptedBoard(1000.0, held_s=0.5 * ARM_S))
    messages = [e[3] for e in events]
    assert any("frames arrived at" in m for m in messages), messages
    assert any(m.startswith("armed: rate 1000/s") for m in messages), messages


@pytest.mark.parametrize("rate_hz", [800.0, 1250.0])
def test_a_board_at_the_wrong_rate_is_refused_by_its_own_clock(rate_hz):
    with pytest.raises(Fault, match=f"board sends {rate_hz:.0f} frames/s by its clock"):
        arm_with(ScriptedBoard(rate_hz))


def test_a_silent_board_is_refused():
    with pytest.raises(Fault, match="the board sent 0 frames"):
        arm_with(ScriptedBoard(1000.0, sends=False))
