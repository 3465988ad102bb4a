"""The discrete-event kernel: a heap of (time_ps, priority, sequence, callback, args).

Kept as small and boring as SimPy's core. Time is an integer number of picoseconds; ties
are broken by priority (lower first) and then by the order of scheduling, so the same
scenario and seed always give the same event order. Cancelling marks the entry; the heap
discards it when it comes to the top.
"""

from __future__ import annotations

import heapq
from collections.abc import Callable
from typing import Any

from emulator.sim.errors import SchedulingError

# An entry is a list so that cancel() can blank its callback in place.
Event = list  # [time_ps, priority, sequence, callback | None, args]

Observer = Callable[[int, Callable[..., Any], tuple], None]


class Kernel:
    """Event heap with integer-picosecond time.

    ``schedule(t, cb, *args)`` calls ``cb(*args)`` when simulated time reaches ``t``.
    ``run(until=t)`` processes every event with time <= t and leaves ``now == t``;
    ``run()`` processes events until none is left.
    """

    __slots__ = ("now", "_heap", "_sequence", "events_processed", "observer", "_stopped")

    def __init__(self) -> None:
        self.now: int = 0
        self._heap: list[Event] = []
        self._sequence: int = 0
        self.events_processed: int = 0
        #: Called as observer(time_ps, callback, args) before each event; None costs nothing.
        self.observer: Observer | None = None
        self._stopped = False

    def schedule(self, time_ps: int, callback: Callable[..., Any], *args: Any, priority: int = 0) -> Event:
        """Schedule ``callback(*args)`` at absolute time ``time_ps``; returns a handle for cancel()."""
        if time_ps < self.now:
            raise SchedulingError(
                f"event at {time_ps} ps is in the past (now {self.now} ps): {getattr(callback, '__qualname__', callback)}"
            )
        self._sequence += 1
        entry = [time_ps, priority, self._sequence, callback, args]
        heapq.heappush(self._heap, entry)
        return entry

    def schedule_in(self, delay_ps: int, callback: Callable[..., Any], *args: Any, priority: int = 0) -> Event:
        """Schedule ``callback(*args)`` ``delay_ps`` picoseconds from now."""
        return self.schedule(self.now + delay_ps, callback, *args, priority=priority)

    @staticmethod
    def cancel(event: Event) -> None:
        """Cancel a scheduled event (no effect if it already ran)."""
        event[3] = None

    def stop(self) -> None:
        """Make the current run() return after the event being processed."""
        self._stopped = True

    def peek(self) -> int | None:
        """Time of the next live event, or None."""
        heap = self._heap
        while heap and heap[0][3] is None:
            heapq.heappop(heap)
        return heap[0][0] if heap else None

    def run(self, until: int | None = None) -> None:
        """Process events in order up to and including ``until`` (or until none is left)."""
        heap = self._heap
        pop = heapq.heappop
        observer = self.observer
        self._stopped = False
        count = 0
        limit = until if until is not None else None
        try:
            while heap:
                entry = heap[0]
                if limit is not None and entry[0] > limit:
                    break
                pop(heap)
                callback = entry[3]
                if callback is None:
                    continue
                self.now = entry[0]
                if observer is not None:
                    observer(entry[0], callback, entry[4])
                count += 1
                callback(*entry[4])
                if self._stopped:
                    return
            if until is not None and until > self.now:
                self.now = until
        finally:
            self.events_processed += count

    def __len__(self) -> int:
        return sum(1 for e in self._heap if e[3] is not None)
