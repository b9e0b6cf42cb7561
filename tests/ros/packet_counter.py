"""Count the IPv4 packets crossing one network interface, by kind, until SIGTERM/SIGINT.

    python tests/ros/packet_counter.py IFACE OUT.json

Run inside a network namespace (``ip netns exec NS ...``, as root: a raw AF_PACKET socket). Every
frame seen on IFACE, both directions, is classified by its IPv4 destination: multicast
(224.0.0.0/4), broadcast (255.255.255.255 or a broadcast MAC), or unicast to a host, and counted
per destination (``a.b.c.d:port`` for UDP, the fragments of a large datagram under its port;
IGMP by address only); the IP payload bytes are summed per direction and per destination.
Writes ``{"multicast": {dst: n}, "broadcast": {dst: n}, "unicast": {dst: n}, "ip_payload_bytes":
{"sent": n, "received": n}, "bytes": {dst: n}, "capture_drops": n}`` (frames the capture socket
itself lost: the counts are exact only when it is 0) to OUT.json when stopped, and
``OUT.json.ready`` once the socket is bound (so the caller knows counting has begun). The multi-host test uses it
to see what DDS discovery and the graph put on the wire between two namespaces
(tests/ros/test_multihost.py).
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
SO_RCVBUFFORCE = 33  # <asm/socket.h>: SO_RCVBUF beyond rmem_max (root)
SOL_PACKET, PACKET_STATISTICS = 263, 6  # struct tpacket_stats {tp_packets, tp_drops}: frames the socket lost
CAPTURE_BUFFER_BYTES = 64 << 20


def classify(frame: bytes, ports: dict[tuple[bytes, bytes, int], str]) -> tuple[str, str, int] | None:
    """(kind, destination 'a.b.c.d[:port]', IP payload bytes) of an Ethernet frame, or None if it
    is not IPv4. kind: 'multicast' | 'broadcast' | 'unicast'.

    A UDP datagram larger than the link's MTU arrives in IP fragments, and only the first carries
    the UDP header: ``ports`` remembers each fragmented datagram's port (by source, destination
    and IP id) for the fragments after it, which the link delivers in order.
    """
    if len(frame) < 34 or struct.unpack('!H', frame[12:14])[0] != ETH_P_IP:
        return None
    ip = frame[14:]
    header_len = (ip[0] & 0x0F) * 4
    total_len, ident, proto = struct.unpack('!H', ip[2:4])[0], struct.unpack('!H', ip[4:6])[0], ip[9]
    flags_offset = struct.unpack('!H', ip[6:8])[0]
    more_fragments, offset = bool(flags_offset & 0x2000), flags_offset & 0x1FFF
    dst = socket.inet_ntoa(ip[16:20])
    port = ''
    if proto == socket.IPPROTO_UDP:
        key = (ip[12:16], ip[16:20], ident)
        if offset == 0 and len(ip) >= header_len + 4:
            port = f':{struct.unpack("!H", ip[header_len + 2 : header_len + 4])[0]}'
            if more_fragments:
                ports[key] = port
        elif offset:
            port = ports.get(key, '') if more_fragments else ports.pop(key, '')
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
    sock.setsockopt(socket.SOL_SOCKET, SO_RCVBUFFORCE, CAPTURE_BUFFER_BYTES)  # a burst must not overflow it
    sock.bind((iface, 0))
    sock.settimeout(0.2)
    stop = []
    signal.signal(signal.SIGTERM, lambda *a: stop.append(1))
    signal.signal(signal.SIGINT, lambda *a: stop.append(1))
    packets: dict[str, Counter] = {'multicast': Counter(), 'broadcast': Counter(), 'unicast': Counter()}
    payload = {'sent': 0, 'received': 0}
    per_destination: Counter = Counter()
    fragmented: dict[tuple[bytes, bytes, int], str] = {}
    Path(str(out) + '.ready').write_text('')
    while not stop:
        try:
            frame, addr = sock.recvfrom(65536)
        except TimeoutError:
            continue
        except InterruptedError:
            continue
        seen = classify(frame, fragmented)
        if seen is None:
            continue
        kind, dst, size = seen
        packets[kind][dst] += 1
        per_destination[dst] += size
        payload['sent' if addr[2] == PACKET_OUTGOING else 'received'] += size
    counts = {k: dict(v) for k, v in packets.items()}
    _, dropped = struct.unpack('II', sock.getsockopt(SOL_PACKET, PACKET_STATISTICS, 8))
    report = {**counts, 'ip_payload_bytes': payload, 'bytes': dict(per_destination), 'capture_drops': dropped}
    out.write_text(json.dumps(report))
    return 0


if __name__ == '__main__':
    raise SystemExit(main(sys.argv))
