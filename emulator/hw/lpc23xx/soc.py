"""The LPC2368: the ARM7TDMI-S core, its memory map, clocks and peripherals, on the kernel.

Memory map: 512 kB flash at 0 (read/execute; a store is a FlashWriteFault), 32 kB SRAM at
0x40000000, 8 kB USB RAM at 0x7FD00000, 16 kB Ethernet RAM at 0x7FE00000, the fast GPIO at
0x3FFFC000, the APB peripherals at 0xE0000000..0xE01FFFFF (a block without a model refuses
the access: PeripheralFault), the VIC at 0xFFFFF000. Anything else is a data or prefetch abort.

Clocks (the system control block, base 0xE01FC000)
    CCLK = the source / (CCLKCFG + 1) with the PLL bypassed, Fcco / (CCLKCFG + 1) with it
    connected, Fcco = 2 M F_in / N from PLLCFG (MSEL = M - 1, NSEL = N - 1), 275..550 MHz.
    The source (CLKSRCSEL) is the 4 MHz internal RC oscillator after reset (modelled as an
    ideal clock) or the main oscillator, the board's crystal, so a drifting crystal moves
    every instruction once the firmware selects it. PLLCON and PLLCFG take effect at a
    valid feed (0xAA then 0x55 to PLLFEED); PLOCK rises ``PLL_LOCK_PS`` after the enabling
    feed (the manual gives no figure: 100 µs is an assumption); SCS OSCSTAT follows OSCEN at
    once (the oscillator's start-up is not modelled). PCLKSEL0/1 divide CCLK by 4 (reset),
    1, 2 or 8 per peripheral. MAMCR/MAMTIM set the core's flash wait states: MAM off, every
    flash access MAMTIM - 1 wait states; partly or fully on, sequential fetches none and
    non-sequential fetches and literal loads MAMTIM - 1 (an approximation: the MAM's
    prefetch, branch-trail and data buffers' hits are not modelled).

Run loop
    The core runs in slices: a slice executes until the next kernel event (its time
    converted to core cycles) and the kernel then runs that event; the next slice starts
    at the instant the core's cycle count has reached. IRQ and FIQ are taken between
    slices, so at a block boundary; while an interrupt is pending but masked by CPSR,
    slices are at most ``MASKED_SLICE`` cycles, so a later unmasking is seen within that.
    PCON IDL stops the core (the rest of the current block still runs); any enabled VIC
    request ends the idle, masked or not, and time jumps to it.

Measurements (``stats()``): instructions, cycles, idle cycles, the latency from each VIC
channel's request to its exception entry (cycles, entry included), the deepest stack
(SRAM painted before the run, the lowest changed word above the image's data), and the
cycles between rising and falling edges of marker pins (the navigation firmware's EKF
convention: P0.20 high during a time update, P0.21 during a measurement update).
"""

from __future__ import annotations

from collections.abc import Callable
from fractions import Fraction

from emulator.hw.arm7.core import FIQ, IRQ, Arm7Core, MmioRefused
from emulator.hw.arm7.errors import Arm7Fault, WatchdogResetFault
from emulator.hw.arm7.image import Image, Region, check_instructions
from emulator.hw.lines import DigitalLine
from emulator.hw.lpc23xx.peripherals import (
    VIC_CHANNELS,
    FastGpio,
    Gpio,
    Peripheral,
    PinConnect,
    Storage,
    Timer,
    Uart,
    Vic,
    Watchdog,
)
from emulator.sim.clock import ClockLike, QuartzClock, ideal_clock
from emulator.sim.kernel import Kernel

__all__ = ["Lpc2368", "LPC2368_MAP", "PLL_LOCK_PS"]

FLASH = Region("flash", 0x00000000, 512 * 1024)
SRAM = Region("SRAM", 0x40000000, 32 * 1024)
USB_RAM = Region("USB RAM", 0x7FD00000, 8 * 1024)
ETH_RAM = Region("Ethernet RAM", 0x7FE00000, 16 * 1024)
LPC2368_MAP = [FLASH, SRAM, USB_RAM, ETH_RAM]
PLL_LOCK_PS = 100 * 10**6
MASKED_SLICE = 64
MAX_SLICE = 200_000
BOOT_CYCLES = 20_000_000
SLICE_PRIORITY = 0  # not after same-instant events: another core (the MCS-51) reslicing at this instant would starve it
PAINT = b"\xa5"

# PCLKSEL field (register, bit) per peripheral (UM10211 tables 40 and 41)
_PCLKSEL = {
    "wdt": (0, 0), "timer0": (0, 2), "timer1": (0, 4), "uart0": (0, 6), "uart1": (0, 8),
    "timer2": (1, 12), "timer3": (1, 14), "uart2": (1, 16), "uart3": (1, 18),
}
_PCLK_DIV = (4, 1, 2, 8)


class SystemControl(Peripheral):
    """The system control block: MAM, PLL, clock selection, power control, PCLKSEL."""

    name = "SCB"

    def __init__(self, soc: "Lpc2368") -> None:
        self.soc = soc
        self.MAMCR, self.MAMTIM = 0, 7
        self.PLLCON = self.PLLCFG = 0
        self._con_shadow = self._cfg_shadow = 0
        self._feed = 0
        self._lock_at = -1
        self.CCLKCFG = 0
        self.CLKSRCSEL = 0
        self.SCS = 0
        self.PCLKSEL = [0, 0]
        self.PCONP = 0x042887DE
        self.MEMMAP = 0
        self.other = Storage("SCB")

    def fcco_hz(self) -> Fraction:
        m = (self.PLLCFG & 0x7FFF) + 1
        n = ((self.PLLCFG >> 16) & 0xFF) + 1
        return 2 * m * self.soc.source_clock().nominal_hz / n

    def locked(self) -> bool:
        if self.soc.booting:
            return bool(self.PLLCON & 1)
        return bool(self.PLLCON & 1) and self._lock_at >= 0 and self.soc.now_ps() >= self._lock_at

    def read32(self, reg: int) -> int:
        if reg == 0x000:
            return self.MAMCR
        if reg == 0x004:
            return self.MAMTIM
        if reg == 0x040:
            return self.MEMMAP
        if reg == 0x080:
            return self._con_shadow
        if reg == 0x084:
            return self._cfg_shadow
        if reg == 0x088:
            return (self.PLLCFG & 0xFF7FFF) | (self.PLLCON & 3) << 24 | (1 << 26 if self.locked() else 0)
        if reg == 0x0C0:
            return 0
        if reg == 0x0C4:
            return self.PCONP
        if reg == 0x104:
            return self.CCLKCFG
        if reg == 0x10C:
            return self.CLKSRCSEL
        if reg == 0x1A0:
            return self.SCS | (0x40 if self.SCS & 0x20 else 0)
        if reg in (0x1A8, 0x1AC):
            return self.PCLKSEL[(reg - 0x1A8) >> 2]
        return self.other.read32(reg)

    def write32(self, reg: int, value: int, mask: int) -> None:
        soc = self.soc
        if reg == 0x000:
            if value & 3 == 3:
                raise MmioRefused("MAMCR 3 is reserved")
            self.MAMCR = value & 3
            soc.mam_changed()
        elif reg == 0x004:
            if not 1 <= value & 7 <= 7:
                raise MmioRefused(f"MAMTIM {value & 7} is reserved (1..7 CCLK per flash access)")
            self.MAMTIM = value & 7
            soc.mam_changed()
        elif reg == 0x040:
            if value & 3 not in (0, 1):
                raise MmioRefused(f"MEMMAP {value & 3}: vectors remapped to boot ROM or SRAM are not modelled")
            self.MEMMAP = value & 3
        elif reg == 0x080:
            self._con_shadow = value & 3
        elif reg == 0x084:
            self._cfg_shadow = value & 0xFF7FFF
        elif reg == 0x08C:
            if value & 0xFF == 0xAA:
                self._feed = 1
            elif value & 0xFF == 0x55 and self._feed == 1:
                self._feed = 0
                self._apply_feed()
            else:
                self._feed = 0
        elif reg == 0x0C0:
            if value & 2:
                raise MmioRefused("PCON PM power-down mode is not modelled (idle, PCON = 1, is)")
            if value & 1:
                soc.request_idle()
        elif reg == 0x0C4:
            self.PCONP = value
        elif reg == 0x104:
            self.CCLKCFG = value & 0xFF
            soc.clocks_changed()
        elif reg == 0x10C:
            if self.PLLCON & 2:
                raise MmioRefused("CLKSRCSEL written while the PLL is connected (UM10211: disconnect it first)")
            if value & 3 == 1 and not self.SCS & 0x20:
                raise MmioRefused("CLKSRCSEL selects the main oscillator, which SCS OSCEN has not enabled")
            if value & 3 == 2:
                raise MmioRefused("CLKSRCSEL 2 (the RTC oscillator) is not modelled")
            self.CLKSRCSEL = value & 3
            soc.clocks_changed()
        elif reg == 0x1A0:
            self.SCS = value & 0x31
        elif reg in (0x1A8, 0x1AC):
            self.PCLKSEL[(reg - 0x1A8) >> 2] = value
            soc.clocks_changed()
        else:
            self.other.write32(reg, value, mask)

    def _apply_feed(self) -> None:
        """A valid feed: PLLCON and PLLCFG take effect (UM10211 section 4.5)."""
        con, cfg = self._con_shadow, self._cfg_shadow
        enable, connect = bool(con & 1), bool(con & 2)
        if enable:
            m, n = (cfg & 0x7FFF) + 1, ((cfg >> 16) & 0xFF) + 1
            f = 2 * m * self.soc.source_clock().nominal_hz / n
            if not 275_000_000 <= f <= 550_000_000:
                raise MmioRefused(f"PLL enabled with M = {m}, N = {n}: Fcco {float(f) / 1e6:.3f} MHz is outside 275..550 MHz")
            if not self.PLLCON & 1 or cfg != self.PLLCFG:
                self._lock_at = self.soc.now_ps() + PLL_LOCK_PS
        else:
            self._lock_at = -1
        self.PLLCFG = cfg
        if enable and connect and not self.PLLCON & 2 and not self.locked():
            raise MmioRefused("PLL connected (PLLC) before PLLSTAT PLOCK was set")
        self.PLLCON = con
        self.soc.clocks_changed()


class _Apb(Peripheral):
    """Dispatch of the APB window by 16 kB block."""

    def __init__(self, blocks: dict[int, Peripheral]) -> None:
        self.blocks = blocks

    def _block(self, offset: int) -> tuple[Peripheral, int]:
        dev = self.blocks.get(offset >> 14)
        if dev is None:
            raise MmioRefused(f"no model of the APB peripheral at 0x{0xE0000000 + (offset & ~0x3FFF):08X}")
        return dev, offset & 0x3FFF

    def read(self, offset: int, size: int) -> int:
        dev, off = self._block(offset)
        return dev.read(off, size)

    def write(self, offset: int, size: int, value: int) -> None:
        dev, off = self._block(offset)
        dev.write(off, size, value)


class Lpc2368:
    """The navigation board's microcontroller: core, memory, clocks and peripherals."""

    def __init__(self, kernel: Kernel, crystal: QuartzClock, image: Image | None = None, *, name: str = "nav",
                 reference: bool = False, check: bool = True) -> None:
        self.kernel = kernel
        self.crystal = crystal
        self.name = name
        self.irc = ideal_clock(f"{name}.irc", 4_000_000)
        self.core = Arm7Core(reference=reference, time_of_cycle=self.time_of_cycle)
        core = self.core
        core.map_flash(FLASH.start, FLASH.size)
        core.map_ram(SRAM.start, SRAM.size, PAINT * SRAM.size)
        core.map_ram(USB_RAM.start, USB_RAM.size)
        core.map_ram(ETH_RAM.start, ETH_RAM.size)
        self.image = image
        self._data_end = SRAM.start
        if image is not None:
            if check:
                check_instructions(image)
            for addr, data in image.segments:
                core.write_memory(addr, data)
            for sym in ("__bss_end__", "_ebss", "__end__", "_end", "end"):
                if sym in image.symbols and SRAM.start <= image.symbols[sym] <= SRAM.end:
                    self._data_end = image.symbols[sym]
                    break
        # the clock tree
        self._cclk: ClockLike = self.irc
        self._anchor_core = 0
        self._anchor_clk = 0
        self.scb = SystemControl(self)
        self._pclks: dict[str, ClockLike] = {}
        # peripherals
        self.vic = Vic(self)
        self.timers = [Timer(self, 0, 4), Timer(self, 1, 5)]
        self.uarts = [Uart(self, 0, 6), Uart(self, 1, 7), Uart(self, 2, 28), Uart(self, 3, 29)]
        self.fio = FastGpio(self)
        self.gpio = Gpio(self.fio)
        self.pinsel = PinConnect()
        self.wdt = Watchdog(self)
        apb = _Apb({
            0: self.wdt, 1: self.timers[0], 2: self.timers[1], 3: self.uarts[0], 4: self.uarts[1],
            10: self.gpio, 11: self.pinsel, 30: self.uarts[2], 31: self.uarts[3], 127: self.scb,
        })
        core.map_mmio(0xE0000000, 0x200000, apb)
        core.map_mmio(0xFFFFF000, 0x1000, self.vic)
        core.map_mmio(0x3FFFC000, 0x4000, self.fio)
        self.mam_changed()
        core.reset(image.entry if image is not None else 0)
        # run state
        self.idle = False
        self._idle_requested = False
        self._idle_since = 0
        self.idle_cycles = 0
        self._slice_event: list | None = None
        self.fault: Arm7Fault | None = None
        self.started = False
        self.latency: dict[str, list[int]] = {}  # source -> [count, sum, min, max]
        self.markers: dict[int, list[int]] = {}  # P0 pin -> [count, sum, max]
        self._marker_rise: dict[int, int] = {}
        self.fio.listeners.append(self._pin_changed)
        self.marker_pins = {20: "time_update", 21: "fix_update"}

    # ------------------------------------------------------------------ clocks

    def source_clock(self) -> ClockLike:
        return self.crystal if self.scb.CLKSRCSEL == 1 else self.irc

    def _compute_cclk(self) -> ClockLike:
        scb = self.scb
        src = self.source_clock()
        div = scb.CCLKCFG + 1
        if scb.PLLCON & 3 == 3:
            m = (scb.PLLCFG & 0x7FFF) + 1
            n = ((scb.PLLCFG >> 16) & 0xFF) + 1
            return src.derive(f"{self.name}.cclk", mul=2 * m, div=n * div)
        return src.derive(f"{self.name}.cclk", mul=1, div=div) if div > 1 else src

    @property
    def cclk(self) -> ClockLike:
        return self._cclk

    def cclk_hz(self) -> Fraction:
        return self._cclk.nominal_hz

    def pclk(self, peripheral: str) -> ClockLike:
        clk = self._pclks.get(peripheral)
        if clk is None:
            reg, bit = _PCLKSEL[peripheral]
            div = _PCLK_DIV[(self.scb.PCLKSEL[reg] >> bit) & 3]
            clk = self._cclk.derive(f"{self.name}.pclk.{peripheral}", div=div)
            self._pclks[peripheral] = clk
        return clk

    def clocks_changed(self) -> None:
        """CCLKCFG, CLKSRCSEL, a PLL feed or PCLKSEL changed: re-anchor the core's cycle
        count and the timers on the new clocks (exact: no cycle is lost or doubled)."""
        t = self.now_ps()
        c = self.core.cycles
        new = self._compute_cclk()
        self._cclk = new
        self._anchor_core = c
        self._anchor_clk = new.cycles_at(t)
        self._pclks.clear()
        for timer in self.timers:
            timer.clock_changed(t)
        self.request_budget_check()

    def time_of_cycle(self, c: int) -> int:
        return self._cclk.time_of_cycle(self._anchor_clk + c - self._anchor_core)

    def cycle_at(self, t_ps: int) -> int:
        return self._anchor_core + self._cclk.cycles_at(t_ps) - self._anchor_clk

    def now_ps(self) -> int:
        """The present for a register access: while the core runs, the end of the block it
        is executing; between slices (a kernel event), the kernel's time."""
        if self._running and not self._booting:
            return max(self.time_of_cycle(self.core.access_cycle()), self.kernel.now)
        return self.kernel.now

    def cycle_now(self) -> int:
        """The core cycle of the present (see :meth:`now_ps`)."""
        if self._running:
            return self.core.access_cycle()
        return self.cycle_at(self.kernel.now)

    _running = False

    def mam_changed(self) -> None:
        ws = self.scb.MAMTIM - 1
        if self.scb.MAMCR == 0:
            self.core.set_flash_wait(ws, ws)
        else:
            self.core.set_flash_wait(0, ws)

    # ------------------------------------------------------------------ pins

    def capture_input(self, timer: int, channel: int) -> Callable[[int, int], None]:
        """A DigitalLine listener driving CAP<timer>.<channel> (P1.18 for CAP1.0, P1.19 for
        CAP1.1, P1.26/P1.27 for CAP0.0/0.1): the edge is captured only while PINSEL selects
        the pin's capture function (3), as on the chip."""
        pins = {(1, 0): (1, 18), (1, 1): (1, 19), (0, 0): (1, 26), (0, 1): (1, 27)}
        port, pin = pins[(timer, channel)]

        def edge(t_ps: int, level: int) -> None:
            if self.pinsel.function(port, pin) == 3:
                self.timers[timer].capture(channel, t_ps, level)

        return edge

    def attach_pps(self, line: DigitalLine) -> None:
        line.listeners.append(self.capture_input(1, 0))

    def _pin_changed(self, t_ps: int, port: int, pin: int, level: int) -> None:
        if port != 0 or pin not in self.marker_pins:
            return
        c = self.core.cycles
        if level:
            self._marker_rise[pin] = c
        elif pin in self._marker_rise:
            d = c - self._marker_rise.pop(pin)
            rec = self.markers.setdefault(pin, [0, 0, 0])
            rec[0] += 1
            rec[1] += d
            rec[2] = max(rec[2], d)

    # ------------------------------------------------------------------ running

    debug = None  # a gdb connection (emulator.gdb.link.DebugLink), see attach_debugger

    def attach_debugger(self, link) -> None:  # noqa: ANN001 - emulator.gdb.link.DebugLink
        """Put the core under gdb: its target adapter's instruction hook stops it at gdb's
        breakpoints, steps and watchpoints (the whole bench waits inside that hook); the run
        loop polls for Ctrl-C; with the link's ``wait`` the core is held at reset until gdb
        says continue. Call before :meth:`start`."""
        self.debug = link
        link.target.link = link

    def start(self, *, booted: bool = False) -> None:
        """Start the core at the kernel's present. ``booted``: the board was powered on
        before time 0 (as the models are): the core first runs from reset to its first idle
        (at most ``BOOT_CYCLES``) with time held at the present, the PLL locking at once,
        and the run's figures count from the end of that boot."""
        if self.started:
            return
        self.started = True
        if self.debug is not None:
            self.debug.hold_at_reset()
        if booted:
            self._boot()
            if self.idle:
                return
        self._schedule_slice(self.kernel.now)

    def _boot(self) -> None:
        core = self.core
        self._booting = True
        self._running = True
        try:
            while core.cycles < BOOT_CYCLES and not self._idle_requested:
                core.run(core.cycles + MAX_SLICE)
        except Arm7Fault as fault:
            self.fault = fault
            raise
        finally:
            self._booting = False
            self._running = False
        self.boot_cycles = core.cycles
        self._anchor_core = core.cycles
        self._anchor_clk = self._cclk.cycles_at(self.kernel.now)
        for ch in range(32):
            if self.vic.rose_at[ch] >= 0:
                self.vic.rose_at[ch] = core.cycles
        for marker in self._marker_rise:
            self._marker_rise[marker] = core.cycles
        if self._idle_requested:
            self._idle_requested = False
            if not self.vic.active:
                self.idle = True
                self._was_idle = True

    _booting = False
    boot_cycles = 0

    @property
    def booting(self) -> bool:
        """True while the boot code runs before the first event (the PLL counts as locked)."""
        return self._booting

    def _schedule_slice(self, t_ps: int) -> None:
        if self._slice_event is not None:
            return
        self._slice_event = self.kernel.schedule(max(t_ps, self.kernel.now), self._slice, priority=SLICE_PRIORITY)

    def request_idle(self) -> None:
        self._idle_requested = True
        self.core.request_stop()

    def note_event(self, t_ps: int) -> None:
        """A peripheral scheduled an event at ``t_ps``: the slice must not run past it."""
        core = self.core
        if t_ps < self.time_of_cycle(core.budget):
            core.budget = max(core.cycles, self.cycle_at(t_ps))

    def request_budget_check(self) -> None:
        self.core.request_stop()

    def interrupt_changed(self) -> None:
        vic = self.vic
        if self.idle:
            if vic.active:
                self._wake()
            return
        cpsr = self.core.cpsr
        if (vic.fiq_pending() and not cpsr & 0x40) or (not cpsr & 0x80 and vic.irq_pending()):
            self.core.request_stop()

    def _wake(self) -> None:
        self.idle = False
        self._schedule_slice(self.kernel.now)

    def watchdog_reset(self) -> None:
        core = self.core
        self.fault = WatchdogResetFault("the watchdog timed out with WDRESET set (the board would reset)",
                                        pc=core.pc, mode=core.mode, state="thumb" if core.thumb else "arm",
                                        cycle=core.cycles, time_ps=self.kernel.now)
        raise self.fault

    def _slice(self) -> None:
        self._slice_event = None
        if self.debug is not None:
            self.debug.poll()
        core = self.core
        now = self.kernel.now
        c_now = self.cycle_at(now)
        if self.time_of_cycle(c_now) < now:
            c_now += 1
        if core.cycles < c_now:  # waking from idle (or the first slice): time jumps
            if self._was_idle:
                self.idle_cycles += c_now - core.cycles
            core.cycles = c_now
        self._was_idle = False
        vic = self.vic
        cpsr = core.cpsr
        if vic.fiq_pending() and not cpsr & 0x40:
            self._enter(FIQ, vic.fiq_source())
        elif not cpsr & 0x80 and vic.irq_pending():
            self._enter(IRQ, vic.irq_source())
        nxt = self.kernel.peek()
        budget = core.cycles + MAX_SLICE
        if nxt is not None:
            budget = min(budget, self.cycle_at(nxt))
        cpsr = core.cpsr
        if (vic.fiq_pending() and cpsr & 0x40) or (vic.irq_pending() and cpsr & 0x80):
            budget = min(budget, core.cycles + MASKED_SLICE)
        budget = max(budget, core.cycles + 1)
        self._idle_requested = False
        self._running = True
        try:
            core.run(budget)
        except Arm7Fault as fault:
            self.fault = fault
            raise
        finally:
            self._running = False
        if self._idle_requested:
            self._idle_requested = False
            if vic.active:  # a request is already there: the idle ends at once
                self._schedule_slice(self.time_of_cycle(core.cycles))
                return
            self.idle = True
            self._was_idle = True
            return
        self._schedule_slice(self.time_of_cycle(core.cycles))

    _was_idle = False

    def _enter(self, kind: str, channel: int) -> None:
        core = self.core
        rose = self.vic.rose_at[channel] if channel >= 0 else -1
        core.enter_exception(kind)
        if rose >= 0:
            name = VIC_CHANNELS.get(channel, f"channel{channel}")
            d = core.cycles - rose
            rec = self.latency.get(name)
            if rec is None:
                self.latency[name] = [1, d, d, d]
            else:
                rec[0] += 1
                rec[1] += d
                rec[2] = min(rec[2], d)
                rec[3] = max(rec[3], d)
            self.vic.rose_at[channel] = -1  # one latency per request

    # ------------------------------------------------------------------ report

    def stack_max_bytes(self) -> int:
        lo = max(self._data_end, SRAM.start)
        data = self.core.read_memory(lo, SRAM.end - lo)
        n = len(data)
        i = 0
        while i < n and data[i] == 0xA5:
            i += 1
        return n - i

    def cycle_counts(self) -> tuple[int, int]:
        """(CCLK cycles from time 0 to the kernel's present, of them idle)."""
        core = self.core
        idle = self.idle_cycles
        if self.idle:
            c_now = self.cycle_at(self.kernel.now)
            idle += max(0, c_now - core.cycles)
        # cycles from time 0 to the kernel's present (the core may have run up to a block past it)
        total = (self.cycle_at(self.kernel.now) if self.started else core.cycles) - self.boot_cycles
        return total, idle

    def max_irq_latency_cycles(self) -> int | None:
        """The longest interrupt latency so far, over every source (None: none taken)."""
        return max((v[3] for v in self.latency.values()), default=None)

    def stats(self) -> dict:
        core = self.core
        total, idle = self.cycle_counts()
        lat = {k: {"min": v[2], "mean": v[1] / v[0], "max": v[3]} for k, v in sorted(self.latency.items())}
        ekf = {self.marker_pins[p]: {"count": v[0], "mean": v[1] / v[0], "max": v[2]} for p, v in sorted(self.markers.items())}
        return {
            "instructions": core.instructions,
            "cycles": total,
            "idle_cycles": idle,
            "idle_fraction": idle / total if total else 0.0,
            "irq_latency_cycles": lat,
            "stack_max_bytes": self.stack_max_bytes(),
            "markers": ekf,
            "cclk_hz": float(self.cclk_hz()),
        }
