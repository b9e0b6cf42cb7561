"""The recorder's count ledger (messages received per topic) and the recovery report built from it."""

from __future__ import annotations

import json
import mmap
import struct
import sys
from pathlib import Path
from typing import Any


class CountLedger:
    """Per-topic message counters in a small memory-mapped side file.

    Every update is a store into a shared file mapping: it is in the kernel's page cache at
    once, so it survives a SIGKILL of the process (not a power cut). Layout (little-endian):
    8-byte magic, uint32 slot count, uint32 used slots, then 256-byte slots of
    (uint16 name length, name, ..., uint64 received at +240, uint64 in complete chunks at +248).
    `counters` is the file as native uint64 words (this format is written on little-endian
    hosts only): ``counters[received_index(slot)] = n`` is the per-message update, one store.
    """

    MAGIC = b'MSACCNT1'
    SLOT = 256
    SLOTS = 512
    HEADER = 16

    def __init__(self, path: str | Path):
        if sys.byteorder != 'little':
            raise RuntimeError('CountLedger: little-endian hosts only')
        self.path = Path(path)
        size = self.HEADER + self.SLOT * self.SLOTS
        with open(self.path, 'wb') as f:
            # real zeros, not a sparse file: a page of the mapping first touched on a full disk
            # would kill the process with SIGBUS; this way a full disk fails here, with ENOSPC
            f.write(bytes(size))
        self._f = open(self.path, 'r+b')
        self._mm = mmap.mmap(self._f.fileno(), size)
        self._closed = False
        self._mm[:8] = self.MAGIC
        struct.pack_into('<II', self._mm, 8, self.SLOTS, 0)
        self._slots: dict[str, int] = {}
        self.counters = memoryview(self._mm).cast('Q')

    @staticmethod
    def received_index(off: int) -> int:
        """Index into `counters` of a slot's received count."""
        return (off + 240) // 8

    def slot(self, topic: str) -> int:
        """Offset of `topic`'s slot (added on first use)."""
        off = self._slots.get(topic)
        if off is not None:
            return off
        used = len(self._slots)
        if used >= self.SLOTS:
            raise RuntimeError('CountLedger: too many topics')
        name = topic.encode('utf-8')[:230]
        off = self.HEADER + used * self.SLOT
        struct.pack_into('<H', self._mm, off, len(name))
        self._mm[off + 2 : off + 2 + len(name)] = name
        struct.pack_into('<QQ', self._mm, off + 240, 0, 0)
        struct.pack_into('<I', self._mm, 12, used + 1)  # publish the slot last
        self._slots[topic] = off
        return off

    def received(self, off: int) -> int:
        return self.counters[(off + 240) // 8]

    def set_received(self, off: int, n: int) -> None:
        self.counters[(off + 240) // 8] = n

    def set_synced(self, off: int, n: int) -> None:
        self.counters[(off + 248) // 8] = n

    def close(self, remove: bool = False) -> None:
        if not self._closed:
            self.counters.release()
            self._mm.flush()
            self._mm.close()
            self._f.close()
            self._closed = True
        if remove:
            self.path.unlink(missing_ok=True)


def read_ledger(path: str | Path) -> dict[str, dict[str, int]]:
    """{topic: {'received': n, 'in_complete_chunks': m}} from a `CountLedger` file."""
    data = Path(path).read_bytes()
    if data[:8] != CountLedger.MAGIC:
        raise ValueError(f'{path} is not a recorder count file')
    _, used = struct.unpack_from('<II', data, 8)
    out = {}
    for i in range(used):
        off = CountLedger.HEADER + i * CountLedger.SLOT
        (n,) = struct.unpack_from('<H', data, off)
        name = data[off + 2 : off + 2 + n].decode('utf-8', 'replace')
        received, synced = struct.unpack_from('<QQ', data, off + 240)
        out[name] = {'received': received, 'in_complete_chunks': synced}
    return out


def ledger_path(bag: str | Path) -> Path:
    return Path(str(bag) + '.counts')


def report_path(bag: str | Path) -> Path:
    return Path(str(bag) + '.report.json')


def recovery_report(bag: str | Path, out_path: str | Path | None = None) -> dict[str, Any]:
    """Recover an (un)finalised bag and say per topic how many messages were lost.

    lost = received by the recorder (its ``.counts`` side file, or the ``.report.json`` of a
    clean stop) − recovered from the complete chunks. With `out_path`, the recovered messages
    are written to a new finalised bag. Returns a JSON-able dict (see the keys).
    """
    from maisac_ros.storage.recovery import recover_bag

    _, rep = recover_bag(bag, out_path=out_path)
    received: dict[str, int] | None = None
    source = None
    if ledger_path(bag).is_file():
        received = {t: v['received'] for t, v in read_ledger(ledger_path(bag)).items()}
        source = str(ledger_path(bag))
    elif report_path(bag).is_file():
        data = json.loads(report_path(bag).read_text())
        received = {t: v['received'] for t, v in data.get('topics', {}).items()}
        source = str(report_path(bag))
    topics = sorted(set(rep.per_topic) | set(received or {}))
    per_topic = {}
    for t in topics:
        got = rep.per_topic.get(t, 0)
        if not got and not (received or {}).get(t, 0):
            continue
        entry: dict[str, Any] = {'recovered': got}
        if received is not None:
            entry['received'] = received.get(t, 0)
            entry['lost'] = max(received.get(t, 0) - got, 0)
        per_topic[t] = entry
    lost = None if received is None else sum(e['lost'] for e in per_topic.values())
    return {
        'bag': str(bag),
        'finalised': rep.finalised,
        'complete_chunks': rep.complete_chunks,
        'recovered': rep.messages,
        'received': None if received is None else sum(received.values()),
        'lost': lost,
        'counts_source': source,
        'stop_reason': rep.stop_reason,
        'recovered_bytes': rep.recovered_bytes,
        'file_bytes': rep.file_bytes,
        'topics': per_topic,
    }
