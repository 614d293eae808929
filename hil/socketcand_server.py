"""A small server of the socketcand protocol (raw mode) on 127.0.0.1, polled from the emulator's loop.

The protocol as python-can's `socketcand` client speaks it: the server greets `< hi >`; the client
asks `< open CHANNEL >` and `< rawmode >`, each answered `< ok >`; then the client sends
`< send ID DLC B0 B1 ... >` (hex) and the server delivers `< frame ID SECONDS.USECONDS HEXDATA >`.
Like a bus, a frame sent by one client reaches the others too. Non-blocking throughout: `poll()`
never waits, so the emulator's timing is not at the mercy of its clients.
"""

from __future__ import annotations

import select
import socket
import time
from dataclasses import dataclass, field

MAX_PENDING = 4096  # characters kept from a client that sends no closing '>'


# python-can's client reads the answer to `< rawmode >` with one recv() and wants exactly `< ok >`:
# frames sent right behind it would arrive in the same read, so they wait this long after the ok
RAW_GRACE_S = 0.05


@dataclass
class _Client:
    sock: socket.socket
    state: str = "greeted"  # greeted -> open -> raw
    buffer: str = ""
    out: bytearray = field(default_factory=bytearray)
    raw_since: float = 0.0


@dataclass
class ServerCounters:
    connections: int = 0
    frames_in: int = 0
    frames_out: int = 0
    bad_messages: int = 0
    dropped_bytes: int = 0  # output a slow client could not take


class SocketcandServer:
    def __init__(self, host: str = "127.0.0.1", port: int = 0, channel: str = "can0"):
        if host not in ("127.0.0.1", "localhost", "::1"):
            raise ValueError(f"the emulator's CAN server binds loopback only, not {host!r}")
        self.channel = channel
        self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.listener.bind(("127.0.0.1", port))
        self.listener.listen(4)
        self.listener.setblocking(False)
        self.port = self.listener.getsockname()[1]
        self.clients: list[_Client] = []
        self.counters = ServerCounters()
        self.silent = False  # fault injection: stop answering (frames in are still taken)

    def _accept(self) -> None:
        while True:
            try:
                sock, _ = self.listener.accept()
            except BlockingIOError:
                return
            sock.setblocking(False)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            client = _Client(sock)
            self.clients.append(client)
            self.counters.connections += 1
            self._reply(client, "< hi >")

    def _reply(self, client: _Client, text: str) -> None:
        client.out += text.encode("ascii")
        self._flush(client)

    def _flush(self, client: _Client) -> None:
        if not client.out:
            return
        try:
            sent = client.sock.send(client.out)
            del client.out[:sent]
        except BlockingIOError:
            pass
        except OSError:
            self._drop(client)
            return
        if len(client.out) > 1 << 20:  # a client this far behind loses frames, not our time
            self.counters.dropped_bytes += len(client.out)
            client.out.clear()

    def _drop(self, client: _Client) -> None:
        try:
            client.sock.close()
        finally:
            if client in self.clients:
                self.clients.remove(client)

    def wait(self, timeout_s: float) -> bool:
        """Block until a client sent something (or one connects), at most timeout_s: the ECUs
        receive as a CAN controller does, when the frame comes, not at their next step."""
        socks = [self.listener] + [c.sock for c in self.clients]
        readable, _, _ = select.select(socks, [], [], max(timeout_s, 0.0))
        return bool(readable)

    def poll(self) -> list[tuple[int, bytes]]:
        """Accept, read and answer; returns the frames clients sent (id, data) since the last poll."""
        self._accept()
        frames = []
        for client in list(self.clients):
            try:
                data = client.sock.recv(65536)
            except BlockingIOError:
                data = None
            except OSError:
                self._drop(client)
                continue
            if data == b"":
                self._drop(client)
                continue
            if data:
                client.buffer += data.decode("ascii", errors="replace")
                frames.extend(self._parse(client))
            self._flush(client)
        return frames

    def _parse(self, client: _Client) -> list[tuple[int, bytes]]:
        frames = []
        while True:
            start = client.buffer.find("<")
            end = client.buffer.find(">", start + 1) if start >= 0 else -1
            if start < 0 or end < 0:
                if len(client.buffer) > MAX_PENDING:
                    client.buffer = ""
                    self.counters.bad_messages += 1
                break
            words = client.buffer[start + 1:end].split()
            client.buffer = client.buffer[end + 1:]
            if client.state == "greeted" and words[:1] == ["open"] and len(words) == 2:
                client.state = "open"
                self._reply(client, "< ok >")
            elif client.state == "open" and words == ["rawmode"]:
                client.state = "raw"
                client.raw_since = time.monotonic()
                self._reply(client, "< ok >")
            elif client.state == "raw" and words[:1] == ["send"] and len(words) >= 3:
                try:
                    can_id = int(words[1], 16)
                    dlc = int(words[2], 16)
                    data = bytes(int(b, 16) for b in words[3:3 + dlc])
                    if len(data) != dlc or dlc > 8:
                        raise ValueError
                except ValueError:
                    self.counters.bad_messages += 1
                    continue
                self.counters.frames_in += 1
                frames.append((can_id, data))
                self._relay(can_id, data, exclude=client)
            else:
                self.counters.bad_messages += 1
        return frames

    def _format(self, can_id: int, data: bytes) -> str:
        now = time.time()
        ident = f"{can_id:03X}" if can_id <= 0x7FF else f"{can_id:08X}"
        return f"< frame {ident} {int(now)}.{int((now % 1) * 1e6):06d} {data.hex().upper()} >"

    def _relay(self, can_id: int, data: bytes, exclude: _Client | None) -> None:
        text = self._format(can_id, data).encode("ascii")
        now = time.monotonic()
        for client in self.clients:
            if client is not exclude and client.state == "raw" and now - client.raw_since >= RAW_GRACE_S:
                client.out += text
                self._flush(client)

    def send(self, can_id: int, data: bytes) -> None:
        """A frame from an emulated device to every client in raw mode."""
        if self.silent:
            return
        self.counters.frames_out += 1
        self._relay(can_id, data, exclude=None)

    def close(self) -> None:
        for client in list(self.clients):
            self._drop(client)
        self.listener.close()
