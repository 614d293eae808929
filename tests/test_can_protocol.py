"""CAN codec: DBC round trips, rolling counters and CRC-8 checked on every frame, bad bytes counted."""

from __future__ import annotations

import cantools
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from daq.can_protocol import (
    DAMPER_CMD,
    DAMPER_STATUS,
    VIB_SETPOINT,
    VIB_STATUS,
    CanCodec,
    MessageChecker,
    crc8,
)

CODEC = CanCodec()


def test_crc8_check_value():
    # SAE J1850 check value for "123456789"
    assert crc8(b"123456789") == 0x4B


@pytest.mark.parametrize(("name", "values"), [
    (DAMPER_CMD, {"level": 0.731, "mode": 1, "frame_seq": 54321}),
    (DAMPER_STATUS, {"level_actual": 0.25, "valve_current": 1.2, "faults": 5, "mode_actual": 0}),
    (VIB_SETPOINT, {"displacement": -0.012345, "enable": 1}),
    (VIB_STATUS, {"displacement_actual": 0.0499, "interlock": 1, "enabled": 0, "faults": 2}),
])
def test_round_trip_with_counter_and_crc(name, values):
    checker = MessageChecker(CODEC)
    for k in range(20):
        data = CODEC.encode(name, values, k)
        got_name, got = checker.check(CODEC.frame_id(name), data)
        assert got_name == name
        for key, v in values.items():
            assert got[key] == pytest.approx(v, abs=1e-6)
        assert got["counter"] == k & 0x0F
    assert checker.counters.frames == 20 and checker.counters.counter_jumps == 0


def test_out_of_range_value_is_refused_at_encode():
    with pytest.raises(cantools.database.EncodeError):
        CODEC.encode(DAMPER_CMD, {"level": 1.5, "mode": 1, "frame_seq": 0}, 0)


def _drawn_values(draw, msg, beyond: str | None = None):
    """Values of every signal but the counter and the CRC, within the DBC's range (or, for the one
    named `beyond`, outside it)."""
    values = {}
    for sig in msg.signals:
        if sig.name in ("counter", "crc"):
            continue
        step = sig.conversion.scale
        if sig.name == beyond:
            far = draw(st.floats(2.0, 1e3)) * step
            values[sig.name] = sig.maximum + far if draw(st.booleans()) else sig.minimum - far
        elif step == 1:
            values[sig.name] = draw(st.integers(int(sig.minimum), int(sig.maximum)))
        else:
            values[sig.name] = draw(st.floats(sig.minimum, sig.maximum))
    return values


@settings(max_examples=300, deadline=None)
@given(data=st.data(), name=st.sampled_from([DAMPER_CMD, DAMPER_STATUS, VIB_SETPOINT, VIB_STATUS]),
       counter=st.integers(0, 255))
def test_the_fast_packer_encodes_as_cantools_does(data, name, counter):
    # the real-time loop's encoder (FieldPacker) against cantools' strict encode, the same values
    msg = CODEC.by_name[name]
    assert CODEC.packers[name] is not None  # every rig message is packed by it
    values = _drawn_values(data.draw, msg)
    expected = bytearray(msg.encode({**values, "counter": counter & 0x0F, "crc": 0}, strict=True))
    expected[7] = crc8(bytes(expected[:7]))
    assert CODEC.encode(name, values, counter) == bytes(expected)
    # a value out of range: both refuse it
    beyond = data.draw(st.sampled_from([s.name for s in msg.signals if s.name not in ("counter", "crc")]))
    bad = _drawn_values(data.draw, msg, beyond)
    with pytest.raises(cantools.database.EncodeError):
        msg.encode({**bad, "counter": 0, "crc": 0}, strict=True)
    with pytest.raises(cantools.database.EncodeError, match=beyond):
        CODEC.encode(name, bad, counter)


@pytest.mark.parametrize("values", [
    {"level": float("nan"), "mode": 1, "frame_seq": 0},
    {"level": float("inf"), "mode": 1, "frame_seq": 0},
    {"level": 0.5, "mode": 1},  # a signal missing
    {"level": 0.5, "mode": 1, "frame_sequence": 0},  # one misspelt: as many signals, not the right ones
    {"level": 0.5, "mode": None, "frame_seq": 0},
    {"level": "0.5", "mode": 1, "frame_seq": 0},
])
def test_what_cannot_be_encoded_is_refused_with_encode_error(values):
    with pytest.raises(cantools.database.EncodeError):
        CODEC.encode(DAMPER_CMD, values, 0)


def test_lost_frames_show_as_counter_jumps():
    checker = MessageChecker(CODEC)
    for k in (0, 1, 2, 5, 6, 6):
        checker.check(CODEC.frame_id(DAMPER_STATUS), CODEC.encode(DAMPER_STATUS, {
            "level_actual": 0.0, "valve_current": 0.0, "faults": 0, "mode_actual": 0}, k))
    assert checker.counters.counter_jumps == 2  # 2 -> 5 and 6 -> 6


@settings(max_examples=300, deadline=None)
@given(frame_id=st.sampled_from([0x100, 0x101, 0x200, 0x201, 0x7FF]), data=st.binary(max_size=12))
def test_random_frames_never_raise(frame_id, data):
    checker = MessageChecker(CODEC)
    result = checker.check(frame_id, data)
    c = checker.counters
    assert (result is not None) == (c.frames == 1)
    assert c.frames + c.unknown_id + c.bad_length + c.bad_crc + c.undecodable == 1


@settings(max_examples=300, deadline=None)
@given(byte=st.integers(0, 7), bit=st.integers(0, 7))
def test_any_single_bit_error_is_caught(byte, bit):
    data = bytearray(CODEC.encode(VIB_SETPOINT, {"displacement": 0.01, "enable": 1}, 7))
    data[byte] ^= 1 << bit
    checker = MessageChecker(CODEC)
    assert checker.check(CODEC.frame_id(VIB_SETPOINT), bytes(data)) is None
    assert checker.counters.bad_crc == 1


@settings(max_examples=200, deadline=None)
@given(frame_id=st.integers(0, 0x7FF), data=st.binary(max_size=8))
def test_the_socketcand_text_is_python_cans(frame_id, data):
    import can
    from can.interfaces.socketcand.socketcand import convert_can_message_to_ascii_message

    from daq.devices import socketcand_send_text

    msg = can.Message(arbitration_id=frame_id, data=data, is_extended_id=False)
    assert socketcand_send_text(frame_id, data) == convert_can_message_to_ascii_message(msg)


def test_an_extended_id_is_refused_by_the_socketcand_text():
    from daq.devices import socketcand_send_text

    with pytest.raises(ValueError, match="11-bit"):
        socketcand_send_text(0x800, b"\x00")


@pytest.mark.parametrize("interface", ["virtual", "socketcand"])
def test_a_ticks_commands_reach_the_devices_whole_on_any_interface(interface):
    # one write on socketcand (python-can's bus has no batch send: its _tcp_send), one frame at a
    # time elsewhere; either way both commands arrive, decodable, in order, counters running
    import can

    from daq.config import CanConfig
    from daq.devices import CanDevices
    from hil.socketcand_server import SocketcandServer

    server = SocketcandServer() if interface == "socketcand" else None
    listener = can.Bus(interface="virtual", channel="tick-test") if interface == "virtual" else None
    devices = CanDevices(CanConfig(interface=interface, channel="tick-test" if interface == "virtual" else "can0",
                                   port=server.port if server else 0))
    try:
        if server is not None:
            import threading
            import time

            stop = threading.Event()
            got: list[tuple[int, bytes]] = []

            def serve():
                while not stop.is_set():
                    got.extend(server.poll())
                    time.sleep(0.001)

            thread = threading.Thread(target=serve, daemon=True)
            thread.start()
        devices.open()
        for k in range(3):
            devices.send_commands(0.25 * k, 1, 1000 + k, 0.001 * k, True)
        if server is not None:
            deadline = time.monotonic() + 5
            while len(got) < 6 and time.monotonic() < deadline:
                time.sleep(0.01)
            stop.set()
            thread.join(2)
            frames = got
        else:
            frames = [(m.arbitration_id, bytes(m.data)) for m in iter(lambda: listener.recv(0.5), None)]
        checker = MessageChecker(CODEC)
        decoded = [checker.check(fid, data) for fid, data in frames]
        assert [name for name, _ in decoded] == [DAMPER_CMD, VIB_SETPOINT] * 3
        assert [v["frame_seq"] for name, v in decoded if name == DAMPER_CMD] == [1000, 1001, 1002]
        assert checker.counters.counter_jumps == 0 and devices.sent == 6
    finally:
        devices.close()
        if server is not None:
            server.close()
        if listener is not None:
            listener.shutdown()
