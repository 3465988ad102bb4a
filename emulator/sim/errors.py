"""Errors of the simulation kernel.

::

    SimError(Exception)
    ├── InexactTimeError(SimError, ValueError)   a unit conversion would lose picoseconds
    ├── SchedulingError(SimError, ValueError)    an event scheduled in the past
    └── ClockRangeError(SimError, ValueError)    a clock asked about a time or cycle before 0
"""

from __future__ import annotations


class SimError(Exception):
    """Base of every error raised by ``emulator.sim``."""


class InexactTimeError(SimError, ValueError):
    """A conversion to picoseconds would round, and no rounding mode was named."""


class SchedulingError(SimError, ValueError):
    """An event was scheduled before the current simulated time."""


class ClockRangeError(SimError, ValueError):
    """A clock was asked about a negative time or cycle number."""
