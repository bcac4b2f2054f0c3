"""Approximate time matching of two streams (colour and depth), message_filters style.

The pairing rule, the same offline and online: a colour message and a depth message are a pair when
each is the other's nearest-stamped message in the other stream (ties go to the earlier one) and their
stamps differ by at most ``slop``. A message in no pair is dropped (counted).

``ApproxTimeMatcher`` (the fast, online path) keeps a bounded queue per stream and emits a pair as soon
as no message still to come can change it: stamps increase per stream, so once stream B has reached
stamp ``t`` no later B message is nearer to an A message at ``t`` or before. It is exact (the same pairs as
``match_reference`` over the whole streams) while no queue overflows; an overflow drops the oldest message
of that stream (counted in ``dropped_queue``). ``match_reference`` is the slow, obvious reference.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Generic, TypeVar

T = TypeVar("T")
COLOR, DEPTH = 0, 1


def _nearest(stamps: Sequence[int], t: int) -> int | None:
    """Index of the stamp nearest ``t`` (ties: the earlier), brute force."""
    best: int | None = None
    for i, s in enumerate(stamps):
        if best is None or abs(s - t) < abs(stamps[best] - t):
            best = i
    return best


def match_reference(color: Sequence[int], depth: Sequence[int], slop_ns: int) -> list[tuple[int, int]]:
    """The pairs (colour stamp, depth stamp) of the rule above over whole streams (strictly increasing
    stamps each), in time order. O(n m): the reference for ``ApproxTimeMatcher``."""
    out: list[tuple[int, int]] = []
    for c in color:
        j = _nearest(depth, c)
        if j is None:
            continue
        d = depth[j]
        i = _nearest(color, d)
        if i is not None and color[i] == c and abs(c - d) <= slop_ns:
            out.append((c, d))
    return out


@dataclass
class MatcherStats:
    pairs: int = 0
    unmatched: list[int] = field(default_factory=lambda: [0, 0])  # per stream: in no pair
    out_of_order: list[int] = field(default_factory=lambda: [0, 0])  # stamp not after the previous one
    dropped_queue: list[int] = field(default_factory=lambda: [0, 0])  # queue full: oldest dropped


class ApproxTimeMatcher(Generic[T]):
    """Online pairing of colour (stream 0) and depth (stream 1) items by stamp (integer nanoseconds).

    ``push(stream, stamp_ns, item)`` returns the pairs that became final, oldest first, as
    ``(colour stamp, colour item, depth stamp, depth item)``; ``flush()`` ends both streams."""

    def __init__(self, slop_ns: int, queue_size: int = 10) -> None:
        if slop_ns <= 0 or queue_size < 1:
            raise ValueError("slop_ns must be > 0 and queue_size >= 1")
        self.slop_ns = int(slop_ns)
        self.queue_size = int(queue_size)
        self._stamps: tuple[list[int], list[int]] = ([], [])
        self._items: tuple[list[T], list[T]] = ([], [])
        self._last: list[float] = [-math.inf, -math.inf]  # newest stamp seen per stream
        self._ghost: list[int | None] = [None, None]  # newest stamp removed from each queue
        self.stats = MatcherStats()

    def pending(self) -> tuple[int, int]:
        return len(self._stamps[0]), len(self._stamps[1])

    def push(self, stream: int, stamp_ns: int, item: T) -> list[tuple[int, T, int, T]]:
        if stream not in (COLOR, DEPTH):
            raise ValueError(f"stream must be 0 (colour) or 1 (depth), got {stream}")
        if stamp_ns <= self._last[stream]:
            self.stats.out_of_order[stream] += 1
            return []
        self._last[stream] = stamp_ns
        st, it = self._stamps[stream], self._items[stream]
        st.append(int(stamp_ns))
        it.append(item)
        out = self._drain()
        if len(st) > self.queue_size:  # still waiting after the drain: bounded memory
            self._drop(stream, 0)
            self.stats.dropped_queue[stream] += 1
            out += self._drain()
        return out

    def flush(self) -> list[tuple[int, T, int, T]]:
        """Both streams ended: everything queued is now final."""
        self._last = [math.inf, math.inf]
        out = self._drain()
        for s in (COLOR, DEPTH):
            while self._stamps[s]:
                self._drop(s, 0)
                self.stats.unmatched[s] += 1
        return out

    # -- internals ------------------------------------------------------------------------------
    def _drop(self, stream: int, i: int) -> tuple[int, T]:
        st, it = self._stamps[stream], self._items[stream]
        s, x = st.pop(i), it.pop(i)
        g = self._ghost[stream]
        self._ghost[stream] = s if g is None else max(g, s)
        return s, x

    def _nearest(self, stream: int, t: int) -> tuple[int | None, bool]:
        """(queue index of the stamp in ``stream`` nearest ``t``, or None; True when the newest removed
        stamp of ``stream`` is nearer than it, ties to the earlier)."""
        st = self._stamps[stream]
        j = bisect.bisect_left(st, t)
        best: int | None = None
        for k in (j - 1, j):
            if 0 <= k < len(st) and (best is None or abs(st[k] - t) < abs(st[best] - t)):
                best = k
        g = self._ghost[stream]  # older than every queued stamp of its stream: it wins ties
        return best, g is not None and (best is None or abs(g - t) <= abs(st[best] - t))

    def _drain(self) -> list[tuple[int, T, int, T]]:
        out: list[tuple[int, T, int, T]] = []
        while (self._stamps[0] and self._stamps[1]) or self._final_single():
            c, d = self._stamps[0], self._stamps[1]
            s = COLOR if not d or (c and c[0] <= d[0]) else DEPTH
            o = 1 - s
            x = self._stamps[s][0]
            if self._last[o] < x:  # x's nearest in the other stream may still arrive
                break
            j, ghost_nearer = self._nearest(o, x)
            y = None if j is None else self._stamps[o][j]
            if y is None or ghost_nearer or abs(y - x) > self.slop_ns:
                self._drop(s, 0)
                self.stats.unmatched[s] += 1
                continue
            if self._last[s] < y:  # y's nearest in x's stream may still arrive
                break
            i, ghost_nearer = self._nearest(s, y)
            if ghost_nearer or i != 0:
                self._drop(s, 0)
                self.stats.unmatched[s] += 1
                continue
            assert j == 0  # x is the oldest message queued: its nearest is the other queue's head
            xs, xi = self._drop(s, 0)
            ys, yi = self._drop(o, 0)
            self.stats.pairs += 1
            out.append((xs, xi, ys, yi) if s == COLOR else (ys, yi, xs, xi))
        return out

    def _final_single(self) -> bool:
        """One queue is empty but the other's oldest message can already be judged (it has no partner)."""
        for s in (COLOR, DEPTH):
            if self._stamps[s] and not self._stamps[1 - s] and self._last[1 - s] >= self._stamps[s][0]:
                return True
        return False
