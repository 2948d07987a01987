"""UDP endpoints of live mode: the vehicle stream in (decoded, ordered, each dropped
datagram counted by cause) and the platform link (commands out, states in)."""

from __future__ import annotations

import selectors
import socket
import time
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from atlas_mpc.errors import AtlasMpcError
from atlas_mpc.live.packets import (
    JsbsimDecoder,
    PacketError,
    StateMessage,
    VehicleSample,
    decode_state,
    decode_vehicle,
)

#: Largest datagram read [bytes] (JSBSim's lines are a few hundred).
MAX_DATAGRAM = 65507
#: Datagrams read per poll at most (a flood cannot hold a period).
MAX_PER_POLL = 256


def parse_address(text: str, what: str) -> tuple[str, int]:
    """``HOST:PORT`` as ``(host, port)``; an :class:`AtlasMpcError` naming ``what``."""
    host, sep, port = str(text).rpartition(":")
    if not sep or not host:
        raise AtlasMpcError(f"{what}: expected HOST:PORT, got {text!r}")
    try:
        number = int(port)
    except ValueError:
        raise AtlasMpcError(f"{what}: port {port!r} is not a number") from None
    if not 0 <= number <= 65535:
        raise AtlasMpcError(f"{what}: port {number} is outside 0-65535")
    return host, number


class UdpEndpoint:
    """A non-blocking UDP socket bound to ``bind``; reads every waiting datagram."""

    def __init__(self, bind: tuple[str, int], what: str) -> None:
        self.what = what
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind(bind)
        except OSError as exc:
            self.sock.close()
            raise AtlasMpcError(f"{what}: cannot listen on {bind[0]}:{bind[1]}: {exc}") from None
        self.sock.setblocking(False)
        self._sel = selectors.DefaultSelector()
        self._sel.register(self.sock, selectors.EVENT_READ)

    @property
    def address(self) -> tuple[str, int]:
        return self.sock.getsockname()

    def wait(self, timeout: float) -> bool:
        """A datagram is waiting (within ``timeout`` seconds)."""
        return bool(self._sel.select(max(0.0, timeout)))

    def drain(self) -> list[tuple[bytes, tuple, float]]:
        """Every waiting datagram (at most :data:`MAX_PER_POLL`) with the sender and its
        receive time (monotonic [s])."""
        out = []
        for _ in range(MAX_PER_POLL):
            try:
                data, addr = self.sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ICMP port unreachable reported on Linux
                continue
            out.append((data, addr, time.monotonic()))
        return out

    def send(self, data: bytes, addr: tuple[str, int]) -> bool:
        """Send; False when the network refused (counted by the caller, never raised)."""
        try:
            self.sock.sendto(data, addr)
            return True
        except OSError:
            return False

    def close(self) -> None:
        self._sel.close()
        self.sock.close()


@dataclass
class Received:
    """An accepted vehicle sample and when it arrived (monotonic [s])."""

    sample: VehicleSample
    t_recv: float


@dataclass
class VehicleInput:
    """The vehicle stream on a UDP port: ``kind`` ``jsbsim`` (JSBSim's text datagrams)
    or ``atlas`` (:func:`~atlas_mpc.live.packets.decode_vehicle`).

    Samples are accepted in the simulator's time order. A datagram that does not decode
    is dropped by its cause (``malformed``, ``version``, ``non_finite``,
    ``no_labels``); one whose time equals the last accepted one is a ``duplicate``;
    earlier is ``out_of_order`` (an older sequence number) or ``time_backwards``. Time
    going backwards for ``restart_after`` seconds on end is a simulator restart: the
    stream starts again from that sample (``restarts``)."""

    endpoint: UdpEndpoint
    kind: str
    restart_after: float
    jsbsim_labels: list[str] | None = None
    dropped: Counter = field(default_factory=Counter)
    restarts: int = 0
    lost: int = 0  # sequence numbers never seen (atlas packets)
    accepted: int = 0

    def __post_init__(self) -> None:
        if self.kind not in ("jsbsim", "atlas"):
            raise AtlasMpcError(f"input kind {self.kind!r}: expected jsbsim or atlas")
        self._jsbsim = JsbsimDecoder(self.jsbsim_labels) if self.kind == "jsbsim" else None
        self._last: VehicleSample | None = None
        self._backwards_since: float | None = None

    def _decode(self, data: bytes) -> VehicleSample | None:
        if self._jsbsim is not None:
            return self._jsbsim.decode(data)
        return decode_vehicle(data)

    def _order(self, s: VehicleSample, now: float) -> str | None:
        """None to accept ``s``, else the cause of its drop."""
        last = self._last
        if last is None or s.t > last.t:
            self._backwards_since = None
            return None
        if s.t == last.t:
            return "duplicate"
        if self._backwards_since is None:
            self._backwards_since = now
        if now - self._backwards_since >= self.restart_after:
            self.restarts += 1
            self._backwards_since = None
            return None
        if s.seq is not None and last.seq is not None and s.seq < last.seq:
            return "out_of_order"
        return "time_backwards"

    def poll(self) -> list[Received]:
        """The samples accepted from the datagrams waiting now, in order."""
        out = []
        for data, _addr, t_recv in self.endpoint.drain():
            try:
                s = self._decode(data)
            except PacketError as exc:
                self.dropped[exc.cause] += 1
                continue
            if s is None:  # JSBSim's <LABELS>
                continue
            cause = self._order(s, t_recv)
            if cause is not None:
                self.dropped[cause] += 1
                continue
            if s.seq is not None and self._last is not None and self._last.seq is not None:
                self.lost += max(0, s.seq - self._last.seq - 1)
            self._last = s
            self.accepted += 1
            out.append(Received(s, t_recv))
        return out


@dataclass
class PlatformLink:
    """The platform's link: commands to ``peer``, states from it (sent back to the
    socket the commands leave from). States older than the newest already seen are
    dropped (``stale_state``), undecodable ones by cause."""

    endpoint: UdpEndpoint
    peer: tuple[str, int]
    dropped: Counter = field(default_factory=Counter)
    send_failures: int = 0

    def __post_init__(self) -> None:
        self.latest: StateMessage | None = None
        self.t_latest = -np.inf  # receive time of the latest state (monotonic [s])

    def send(self, data: bytes) -> None:
        if not self.endpoint.send(data, self.peer):
            self.send_failures += 1

    def poll(self) -> None:
        for data, _addr, t_recv in self.endpoint.drain():
            try:
                s = decode_state(data)
            except PacketError as exc:
                self.dropped[exc.cause] += 1
                continue
            if self.latest is not None and s.seq < self.latest.seq:
                self.dropped["stale_state"] += 1
                continue
            self.latest, self.t_latest = s, t_recv

    def wait_for(self, seq: int, deadline: float) -> bool:
        """Poll until the state answering command ``seq`` arrives or the monotonic
        ``deadline`` passes; True when it arrived."""
        while True:
            self.poll()
            if self.latest is not None and self.latest.seq >= seq:
                return True
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            self.endpoint.wait(left)
