"""Per-CPI assembly of per-pulse messages with loss accounting (pure Python, no rclpy)."""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np


# ---------------------------------------------------------------------------------------- CPIs
@dataclass
class _OpenCpi:
    cpi: int
    parts: dict[str, list]  # part -> L slots (None = missing)
    filled: int = 0  # slots not None, over every part
    malformed: int = 0
    out_of_order: int = 0
    last_index: dict[str, int] = field(default_factory=dict)
    touched: float = field(default_factory=time.monotonic)
    batches: dict[str, Any] = field(default_factory=dict)  # part -> its L values as one object (`add_cpi`)


@dataclass(frozen=True)
class ClosedCpi:
    """A CPI handed to the node: per part, the L slots (None where the message never came)."""

    cpi: int
    parts: dict[str, list]
    expected: int
    received: int  # pulses with every part present
    malformed: int
    out_of_order: int
    design_held: bool = False  # the CPI went out with the design in force (its replan missed the deadline)
    #: part -> the object its L slots came from in one step (`CpiAssembler.add_cpi`'s ``batch``:
    #: e.g. the CPI's arrays, so a consumer need not stack them again); absent if they came otherwise
    batches: dict[str, Any] = field(default_factory=dict)

    @property
    def complete(self) -> bool:
        return self.received == self.expected

    def missing(self) -> dict[str, int]:
        """Per part, how many of the L pulses never came (parts with none missing left out)."""
        gaps = {p: sum(v is None for v in slots) for p, slots in self.parts.items()}
        return {p: n for p, n in gaps.items() if n}

    def present(self) -> np.ndarray:
        """(L,) bool: pulses with every part."""
        if self.complete:
            return np.ones(self.expected, bool)
        slots = list(self.parts.values())
        return np.array([all(s[i] is not None for s in slots) for i in range(self.expected)], bool)


class CpiAssembler:
    """Collects per-pulse messages (one or more parts per pulse) into CPIs and accounts for losses.

    * A CPI closes as soon as every part of every pulse is in (the normal, lockstep case).
    * It closes incomplete once every part's stream has moved ``max_open`` CPIs past it (each
      stream is in order: reliable DDS keeps one writer's order), or when nothing arrived for
      it for ``timeout_s``, or when more than ``max_held`` CPIs are open.
    * CPIs skipped entirely (no message at all, but a later one came, or ``started`` announced
      them) are reported as closed with 0 pulses.
    * A message for a closed CPI, or a duplicate, counts as out of order; malformed messages are
      counted against their CPI when it can be read (else the next CPI to close).
    """

    def __init__(
        self, n_pulses: int, parts: Sequence[str], max_open: int = 3, timeout_s: float = 2.0, max_held: int = 1024
    ):
        self.n_pulses = int(n_pulses)
        self.part_names = tuple(parts)
        self.n_slots = self.n_pulses * len(self.part_names)
        self.max_open = int(max_open)
        self.timeout_s = float(timeout_s)
        self.max_held = int(max_held)
        self.open: dict[int, _OpenCpi] = {}
        self.next_new = 0  # every CPI below this was opened (or skipped) already
        self.highest = {p: -1 for p in self.part_names}
        self.closed: set[int] = set()
        self.held: set[int] = set()  # CPIs announced with design_held (`started`)
        self._pending_malformed = 0
        self._pending_late = 0

    def _new(self, cpi: int) -> _OpenCpi:
        return _OpenCpi(cpi, {p: [None] * self.n_pulses for p in self.part_names})

    def _close(self, oc: _OpenCpi) -> ClosedCpi:
        del self.open[oc.cpi]
        self.closed.add(oc.cpi)
        if len(self.closed) > 4096:
            self.closed = {c for c in self.closed if c > oc.cpi - 1024}
        if oc.filled == self.n_slots:  # every slot in (the usual case): no pulse to look at
            received = self.n_pulses
        else:
            slots = list(oc.parts.values())
            received = sum(1 for i in range(self.n_pulses) if all(s[i] is not None for s in slots))
        malformed, late = oc.malformed + self._pending_malformed, oc.out_of_order + self._pending_late
        self._pending_malformed = self._pending_late = 0
        held = oc.cpi in self.held
        self.held.discard(oc.cpi)
        return ClosedCpi(oc.cpi, oc.parts, self.n_pulses, received, malformed, late, held, oc.batches)

    def _open_through(self, cpi: int) -> _OpenCpi | None:
        if cpi in self.closed or (cpi < self.next_new and cpi not in self.open):
            return None
        while self.next_new <= cpi:
            self.open[self.next_new] = self._new(self.next_new)
            self.next_new += 1
        return self.open.get(cpi)

    def _moved_on(self, out: list[ClosedCpi]) -> None:
        horizon = min(self.highest.values()) - self.max_open
        for k in sorted(self.open):
            if k <= horizon or len(self.open) > self.max_held:
                out.append(self._close(self.open[k]))
            else:
                break

    def add(self, cpi: int, pulse: int, part: str, value: Any) -> list[ClosedCpi]:
        """Store one message; returns the CPIs this closed (usually none, or the completed one)."""
        out: list[ClosedCpi] = []
        n_open = len(self.open)
        oc = self._open_through(cpi)
        # CPIs close for falling behind only when a stream moved on or a CPI was opened
        moved = len(self.open) > n_open
        if cpi > self.highest[part]:
            self.highest[part] = cpi
            moved = True
        if oc is None:
            self._pending_late += 1
            if moved:
                self._moved_on(out)
            return out
        slots = oc.parts[part]
        if slots[pulse] is not None:
            oc.out_of_order += 1  # duplicate
        else:
            if pulse < oc.last_index.get(part, -1):
                oc.out_of_order += 1  # accepted, but counted: the stream reordered
            oc.last_index[part] = pulse
            slots[pulse] = value
            oc.filled += 1
            oc.touched = time.monotonic()
            if oc.filled == self.n_slots:
                out.append(self._close(oc))
        if moved:
            self._moved_on(out)
        return out

    def add_cpi(self, cpi: int, part: str, values: Sequence[Any], batch: Any = None) -> list[ClosedCpi]:
        """Store one part of a CPI's L pulses at once (``values[l]`` is pulse l's: a CPI batch, or
        a reference that carries the CPI's L symbols): the same as L `add` calls in pulse order,
        the usual case (none of them in yet) in one step. ``batch``: the object the L values are
        of (a decoded batch's arrays), kept in the closed CPI's ``batches[part]`` when every
        slot of the part holds its value (not when a slot was filled before: a duplicate)."""
        out = self.add(cpi, 0, part, values[0])  # opens CPIs, moves the stream on, or counts it late
        oc = self.open.get(cpi)
        if oc is None or any(slot is not None for slot in oc.parts[part][1:]):
            for pulse in range(1, len(values)):  # closed already, or duplicates: pulse by pulse
                out += self.add(cpi, pulse, part, values[pulse])
            return out
        if batch is not None and oc.parts[part][0] is values[0]:
            oc.batches[part] = batch
        oc.parts[part][1:] = values[1:]
        oc.filled += len(values) - 1
        oc.last_index[part] = len(values) - 1
        oc.touched = time.monotonic()
        if oc.filled == self.n_slots:
            out.append(self._close(oc))
        return out

    def started(self, cpi: int, design_held: bool = False) -> list[ClosedCpi]:
        """bs_tx announced CPI ``cpi`` (its probing or DL reference): CPIs up to it are expected,
        so one whose every message was lost is still reported (closed by the timeout);
        ``design_held`` (the reference's flag) goes into its `ClosedCpi`."""
        if cpi < self.next_new + 2 * self.max_held and self._open_through(cpi) is not None and design_held:
            self.held.add(cpi)
        return []

    def malformed(self, cpi: int | None) -> list[ClosedCpi]:
        """Count one malformed message (against ``cpi`` if readable)."""
        oc = self._open_through(cpi) if cpi is not None and cpi <= self.next_new + 2 * self.max_held else None
        if oc is None:
            self._pending_malformed += 1
        else:
            oc.malformed += 1
            oc.touched = time.monotonic()
        return []

    def expire(self, now: float | None = None) -> list[ClosedCpi]:
        """Close CPIs that received nothing for ``timeout_s`` (call from a timer)."""
        now = time.monotonic() if now is None else now
        return [
            self._close(oc)
            for oc in sorted(list(self.open.values()), key=lambda o: o.cpi)
            if now - oc.touched > self.timeout_s
        ]
