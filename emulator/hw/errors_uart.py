"""UART configuration errors (kept apart so emulator.hw.errors can grow independently)."""

from __future__ import annotations


class UartConfigError(ValueError):
    """A UART was configured with a value the hardware cannot take (the message names it)."""
