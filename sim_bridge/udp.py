"""Non-blocking UDP datagram I/O: the one receive loop and send of the vehicle's links and the fault proxy.

Standard library only, so that ``scripts/udp_fault_proxy.py`` can use it without
pulling in the vehicle (``sim_bridge/__init__.py`` imports nothing).
"""

from __future__ import annotations

import socket
from collections.abc import Callable, Iterator

Address = tuple[str, int]

# Largest UDP payload; MAVLink 2 packets are at most 280 bytes, several may share a datagram.
MAX_DATAGRAM = 65535


def receive_datagrams(
    sock: socket.socket, limit: int, on_error: Callable[[OSError], None] | None = None
) -> Iterator[tuple[bytes, Address]]:
    """The datagrams waiting on non-blocking ``sock``, at most ``limit`` (so one busy peer cannot
    starve the caller's loop), as ``(data, sender)``.

    A receive error (ECONNREFUSED: an ICMP "port unreachable" for something we sent
    earlier, and the like) skips to the next datagram; ``on_error`` hears of it.
    """
    for _ in range(limit):
        try:
            data, addr = sock.recvfrom(MAX_DATAGRAM)
        except BlockingIOError:
            return
        except OSError as err:
            if on_error is not None:
                on_error(err)
            continue
        yield data, addr


def send_datagram(sock: socket.socket, data: bytes, addr: Address) -> OSError | None:
    """Send one datagram; the error instead of raising it (nobody listening, buffer full, ...)."""
    try:
        sock.sendto(data, addr)
    except OSError as err:
        return err
    return None
