"""insfil emulator: the bench around the two boards (time, hardware, runs, outputs)."""

__version__ = "0.1.0"
