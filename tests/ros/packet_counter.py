"""Count the IPv4 packets crossing one network interface, by kind, until SIGTERM/SIGINT.

    python tests/ros/packet_counter.py IFACE OUT.json

Run inside a network namespace (``ip netns exec NS ...``, as root: a raw AF_PACKET socket). Every
frame seen on IFACE, both directions, is classified by its IPv4 destination: multicast
(224.0.0.0/4), broadcast (255.255.255.255 or a broadcast MAC), or unicast to a host, and
counted per destination (``a.b.c.d:port`` for UDP, the port read from a datagram's first
fragment; IGMP and later fragments by address only); the IP payload bytes are summed per
direction. Writes ``{"multicast": {dst: n}, "broadcast": {dst: n}, "unicast": {dst: n},
"ip_payload_bytes": {"sent": n, "received": n}, "bytes": {dst: n}}`` to OUT.json when stopped, and
``OUT.json.ready`` once the socket is bound (so the caller knows counting has begun). The
multi-host test uses it to see what DDS discovery and the graph put
on the wire between two namespaces (tests/ros/test_multihost.py).
"""

from __future__ import annotations

import json
import signal
import socket
import struct
import sys
from collections import Counter
from pathlib import Path

ETH_P_ALL = 0x0003
ETH_P_IP = 0x0800
PACKET_OUTGOING = 4


def classify(frame: bytes) -> tuple[str, str, int] | None:
    """(kind, destination 'a.b.c.d[:port]', IP payload bytes) of an Ethernet frame, or None if it
    is not IPv4. kind: 'multicast' | 'broadcast' | 'unicast'."""
    if len(frame) < 34 or struct.unpack('!H', frame[12:14])[0] != ETH_P_IP:
        return None
    ip = frame[14:]
    header_len = (ip[0] & 0x0F) * 4
    total_len, proto = struct.unpack('!H', ip[2:4])[0], ip[9]
    dst = socket.inet_ntoa(ip[16:20])
    port = ''
    first_fragment = struct.unpack('!H', ip[6:8])[0] & 0x1FFF == 0  # later ones carry no UDP header
    if proto == socket.IPPROTO_UDP and first_fragment and len(ip) >= header_len + 4:
        port = f':{struct.unpack("!H", ip[header_len + 2 : header_len + 4])[0]}'
    first = ip[16]
    if 224 <= first <= 239:
        kind = 'multicast'
    elif dst == '255.255.255.255' or frame[:6] == b'\xff' * 6:
        kind = 'broadcast'
    else:
        kind = 'unicast'
    return kind, dst + port, total_len - header_len


def main(argv: list[str]) -> int:
    iface, out = argv[1], Path(argv[2])
    sock = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(ETH_P_ALL))
    sock.bind((iface, 0))
    sock.settimeout(0.2)
    stop = []
    signal.signal(signal.SIGTERM, lambda *a: stop.append(1))
    signal.signal(signal.SIGINT, lambda *a: stop.append(1))
    packets: dict[str, Counter] = {'multicast': Counter(), 'broadcast': Counter(), 'unicast': Counter()}
    payload = {'sent': 0, 'received': 0}
    per_destination: Counter = Counter()
    Path(str(out) + '.ready').write_text('')
    while not stop:
        try:
            frame, addr = sock.recvfrom(65536)
        except TimeoutError:
            continue
        except InterruptedError:
            continue
        seen = classify(frame)
        if seen is None:
            continue
        kind, dst, size = seen
        packets[kind][dst] += 1
        per_destination[dst] += size
        payload['sent' if addr[2] == PACKET_OUTGOING else 'received'] += size
    counts = {k: dict(v) for k, v in packets.items()}
    out.write_text(json.dumps({**counts, 'ip_payload_bytes': payload, 'bytes': dict(per_destination)}))
    return 0


if __name__ == '__main__':
    raise SystemExit(main(sys.argv))
