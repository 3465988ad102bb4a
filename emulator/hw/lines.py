"""Digital lines between chips: a level and the listeners that see its edges."""

from __future__ import annotations

from collections.abc import Callable

EdgeListener = Callable[[int, int], None]  # (time_ps, new level)


class DigitalLine:
    """One wire (PPS, RDY, a chip select): edges are reported to listeners in time order."""

    def __init__(self, name: str, level: int = 0) -> None:
        self.name = name
        self.level = level
        self.listeners: list[EdgeListener] = []
        self.edges = 0

    def set(self, t_ps: int, level: int) -> None:
        if level == self.level:
            return
        self.level = level
        self.edges += 1
        for listener in self.listeners:
            listener(t_ps, level)
