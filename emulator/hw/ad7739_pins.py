"""The AD7739's serial pins: /CS, SCLK and DIN driven by a microcontroller, DOUT read back.

:class:`AD7739Pins` turns pin levels, each at its own instant, into the byte transactions
of :meth:`emulator.hw.ad7739.AD7739.spi_transfer`. SPI mode 3 (CPOL = 1, CPHA = 1) as the
datasheet describes [V, HARDWARE.md]: SCLK idles high; on each falling edge the chip puts
its next bit on DOUT; on each rising edge it samples DIN. Bits go MSB first.

* A byte is complete at its 8th rising SCLK edge: that instant is the byte's time for the
  register model (a mode write starts conversions at the first MCLK edge after it).
* The bit DOUT shows during a byte is from :meth:`AD7739.dout_byte`, asked when the byte's
  first bit is due (after the previous byte was taken): the rest of a read in progress.
* /CS high: DOUT is high impedance (read as 1, the MCU port's pull-up) and SCLK edges are
  ignored; a byte left incomplete when /CS rises is dropped (counted in
  :attr:`partial_bytes`) [P: the chip's bit counter resets with /CS]. /CS is not an access
  delimiter of the register model (see ad7739.py).
* Levels that change at the same instant take effect in the order /CS, DIN, SCLK (a port
  write that lowers /CS and SCLK together starts the byte's first bit).

/RESET is watched too: a low level resets the chip (:meth:`AD7739.reset`) at its falling edge.
"""

from __future__ import annotations

from collections.abc import Callable

from emulator.hw.ad7739 import AD7739

__all__ = ["AD7739Pins"]


def _same(t: int) -> int:
    return t


class AD7739Pins:
    """Pin-level front end of one AD7739 (see the module docstring)."""

    def __init__(self, adc: AD7739, on_byte: Callable[[int, int, int], None] | None = None) -> None:
        self.adc = adc
        #: called as on_byte(t_ps, byte in, byte out) after each completed byte
        self.on_byte = on_byte
        self.cs = 1
        self.sclk = 1
        self.din = 1
        self.reset_n = 1
        self.dout = 1
        self._bits = 0
        self._shift = 0
        self._out = 0x00
        self.bytes_transferred = 0
        self.partial_bytes = 0

    def drive(self, t_ps: int, *, cs: int, sclk: int, din: int, reset_n: int = 1) -> None:
        """The pins' levels from ``t_ps`` on (0 or 1 each); returns nothing, see :attr:`dout`."""
        self.drive_at(t_ps, _same, cs, sclk, din, reset_n)

    def drive_at(self, k: int, time_of: Callable[[int], int], cs: int, sclk: int, din: int,
                 reset_n: int = 1) -> None:
        """:meth:`drive` for a board that counts its own time: the levels from its instant
        ``k`` on, ``time_of(k)`` the picosecond instant, asked only when the chip acts on it
        (a completed byte, /RESET falling), not at every SCLK edge."""
        if reset_n != self.reset_n:
            self.reset_n = reset_n
            if not reset_n:
                self.adc.reset(time_of(k))
                self._bits = self._shift = 0
                self._out = 0x00
        if cs != self.cs:
            self.cs = cs
            if cs:
                if self._bits:
                    self.partial_bytes += 1
                self._bits = self._shift = 0
                self.dout = 1
            else:
                self._out = self.adc.dout_byte()
        self.din = din
        if sclk == self.sclk:
            return
        self.sclk = sclk
        if self.cs or not self.reset_n:
            return
        if not sclk:  # falling: the chip's next bit onto DOUT
            self.dout = (self._out >> (7 - self._bits)) & 1
            return
        self._shift = ((self._shift << 1) | din) & 0xFF
        self._bits += 1
        if self._bits == 8:
            byte = self._shift
            self._bits = self._shift = 0
            t_ps = time_of(k)
            out = self.adc.spi_transfer(t_ps, bytes((byte,)))[0]
            self.bytes_transferred += 1
            self._out = self.adc.dout_byte()
            if self.on_byte is not None:
                self.on_byte(t_ps, byte, out)
