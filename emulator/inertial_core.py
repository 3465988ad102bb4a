"""The inertial board with its MCU executed instruction by instruction (the MCS-51 core).

:class:`InertialCoreBoard` stands where :class:`firmware_model.inertial.InertialFirmware`
stands in the bench when ``inertial_board.firmware`` is not ``"model"``: the same
peripherals, driven by the firmware image through the core's pins and SFRs.

Wiring
------
* Time: core machine cycle ``k`` is the instant ``machine.time_of_cycle(k - base)`` of the
  inertial crystal (f_osc / 12). The board was switched on before simulated time 0 (as the
  model's ``power_on(already_running=True)``): the firmware's boot runs until it first
  waits, all its port activity at t = 0, and that cycle is ``base``.
* P1 -> :class:`emulator.hw.ad7739_pins.AD7739Pins` (P1.0 SCLK, P1.1 DIN, P1.3 /CS,
  P1.4 /RESET): every port write that changes SCLK, /CS or /RESET is a pin change at its
  instant, with DIN as the latch holds it then (the chip samples DIN only at SCLK's rise,
  so a write of DIN alone has nothing for it to do); DOUT -> P1.2.
* /RDY -> P3.2 (/INT0): at the end of every transaction (/CS rising; after every byte for a
  firmware that keeps /CS low) the pin is set to the chip's RDY level, and its next falling
  edge (:meth:`AD7739.next_rdy_low_after`) is queued in the core at its machine cycle.
* SBUF writes -> the board's :class:`emulator.hw.uart.UartTransmitter`, at the instant the
  core starts the frame's start bit; bytes received by the board's UART receiver ->
  :meth:`receive` -> the core's serial port at their mid-stop-bit instant.

Scheduling
----------
The core never runs past the kernel's next event (``Kernel.peek``): whatever that event
does (a byte arriving, a fault) finds the core at or before its instant, so every input
reaches the core at its exact machine cycle. When the core waits (PCON IDL or a wait loop)
its slice ends and the next one is scheduled at its next internal event (a timer flag, the
end of a frame) or /RDY's next fall, whichever comes first; an input arriving meanwhile
first brings the waiting core to its instant (skipping the idle cycles), then is delivered.

Truth and metrics
-----------------
Each frame the firmware sends (23 bytes from SYNC) is decoded and reported to ``on_set``
as a :class:`firmware_model.inertial.SetRecord` whose true sampling instants are the
centroids of the conversions the firmware actually read (the AD7739's ``on_read``), the
bench's truth, not the firmware's. A start handler is the serial interrupt taken (the core
reaching vector 0x0023) with RI set and SBUF = START_CHAR; one that begins a cycle (not
ignored in single mode, not mid-set) is reported to ``cycle_start_listeners``. The board
sees the vector through a breakpoint of its own, set from a byte's delivery until an entry
finds RI clear after it (under gdb it stays): the frame's 23 transmit interrupts a set do
not stop the core, and no entry with RI set is missed.

A fault of the firmware (undefined opcode, stack overflow, PC outside the image) raises
:class:`InertialFirmwareFault` naming the PC, the opcode and the simulated time.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from emulator.errors import InertialFirmwareFault
from emulator.firmware import CONFIG_ADDRESS, CONFIG_MAGIC, CodeImage
from emulator.hw.ad7739 import AD7739, Mode, Reg
from emulator.hw.ad7739_pins import AD7739Pins
from emulator.hw.mcs51 import Mcs51, Mcs51Fault
from emulator.hw.mcs51.ops import CYCLES
from emulator.hw.serial_port import Serial8051
from emulator.hw.uart import FE, UartTransmitter
from emulator.sim.kernel import Kernel
from firmware_model.inertial import InertialFirmwareConfig, SetRecord
from protocol.errors import FrameError
from protocol.inertial import FRAME_LENGTH, START_CHAR, SYNC, SampleSetFrame, decode_frame

__all__ = ["InertialCoreBoard", "InertialFirmwareFault"]

SERIAL_VECTOR = 0x0023
SCON, SBUF = 0x98, 0x99
RI = 0x01
#: the bundled firmware's counters (docs/firmware.md), little-endian 16-bit
COUNTER_ADDRESSES = {"starts_received": 0x1A, "mid_cycle_starts": 0x1C, "free_run_entries": 0x1E}
#: P1 bits whose change the board acts on: SCLK (P1.0), /CS (P1.3), /RESET (P1.4)
P1_WATCHED = 0x19
#: machine cycles the boot may take before the board is "already running" at t = 0
BOOT_LIMIT_MACHINE_CYCLES = 500_000


class _Load:
    """What the per-second CSV reads as ``cpu.busy_cycles``: machine cycles not idle."""

    def __init__(self, board: "InertialCoreBoard") -> None:
        self._board = board

    @property
    def busy_cycles(self) -> int:
        return self._board.busy_machine_cycles


class InertialCoreBoard:
    """The inertial MCU as the MCS-51 core running a firmware image (module docstring)."""

    def __init__(
        self,
        kernel: Kernel,
        machine_clock,  # noqa: ANN001 - a QuartzClock (cycles_at, time_of_cycle)
        serial_tally: Serial8051,
        uart_tx: UartTransmitter,
        adc: AD7739,
        image: CodeImage,
        config: InertialFirmwareConfig,
        on_set: Callable[[SetRecord], None] | None = None,
    ) -> None:
        self.kernel = kernel
        self.clock = machine_clock
        self.serial = serial_tally
        self.tx = uart_tx
        self.adc = adc
        self.cfg = config
        self.image = image
        #: observers of each set sent (SetRecord), called in order
        self.on_set: list[Callable[[SetRecord], None]] = [] if on_set is None else [on_set]
        self.cycle_start_listeners: list[Callable[[int], None]] = []
        #: the run's end: the core is not run past it (None: no end)
        self.end_ps: int | None = None
        self.cpu = _Load(self)
        #: bytes the firmware ignored: the model counts them; the C firmware keeps no such count
        self.bytes_ignored = 0
        self._bundled_layout = image.contains(CONFIG_ADDRESS) and image.code[CONFIG_ADDRESS:CONFIG_ADDRESS + 3] == CONFIG_MAGIC
        self.core = Mcs51(on_port_write=self._port_write, on_serial_tx=self._serial_tx)
        self.core.load([(a, image.code[a:b]) for a, b in image.ranges])
        # the AD7739 acts on SCLK, /CS and /RESET; DIN is sampled at SCLK's rise and rides
        # with those writes. P0, P2, P3 carry nothing the board reads.
        self.core.watch_port(1, P1_WATCHED)
        for port in (0, 2, 3):
            self.core.watch_port(port, 0)
        # the board's own breakpoint at the serial vector (start handlers, see _serial_vector)
        # is set while a received byte may be in SBUF with RI: not for the transmit interrupts
        self._vector_armed = False
        self._rx_due = -1  # core cycle of the last byte delivered
        self.pins = AD7739Pins(adc)
        adc.on_read = self._adc_read
        self._base: int | None = None  # core cycle at simulated time 0 (None while booting)
        self._boot_t = 0
        self._slice_event: list | None = None
        self._rdy_level = 1  # /RDY as last set in the core (a queued fall included)
        self._rdy_fall_at: int | None = None  # core cycle of a queued fall still to come
        self.rdy_stale_edges = 0
        self._dout = 1
        self._cs_toggles = False  # the firmware frames its transactions with /CS
        self._bytes_since_rdy = 0
        self._running = False
        self._held = False  # in reset
        # what the firmware read and sent
        self._read_centroids: dict[int, int] = {}
        self._set_begin_ps = 0
        self._converting = False
        self._cycle_start_ps = 0
        self._started_single = False
        self._frame = bytearray()
        self._frame_write_ps = 0
        self._frame_end_ps = 0
        self._seq16: int | None = None
        self._last_sequence = -1
        #: the next frame's sequence number, unwrapped (as the model's ``sequence``)
        self.sequence = 0
        self.frames_bad = 0
        self.resets = 0
        # statistics carried over resets
        self._prior = {"instructions": 0, "machine_cycles": 0, "idle": 0}
        self._counters_prior = dict.fromkeys(COUNTER_ADDRESSES, 0)
        self._latency: dict[str, list[float]] = {}
        self._stack_max = 0
        #: a gdb connection (emulator.gdb.link.DebugLink), see attach_debugger
        self.debug: Any = None
        self._reset_requested = False

    # ------------------------------------------------------------------ debugging

    def attach_debugger(self, link: Any) -> None:
        """Put the core under a :class:`emulator.gdb.link.DebugLink`: gdb's breakpoints stop
        it (the whole bench waits), stepping and watchpoints run it one instruction at a
        time, ``monitor reset`` resets the board when gdb lets it run again. Call before
        :meth:`power_on`; with the link's ``wait`` the core is held at reset until gdb says
        continue."""
        self.debug = link

    def request_reset(self) -> None:
        """``monitor reset``: the board resets (as its reset pin would) when it runs again."""
        self._reset_requested = True

    def now_ps(self) -> int:
        """The simulated instant the core has reached."""
        return self.time_of(self.core.cycle)

    @property
    def running(self) -> bool:
        """The MCU runs (powered, booted); False takes the board off (``serve`` detaching it)."""
        return self._running and not self._held

    @running.setter
    def running(self, value: bool) -> None:
        self._running = bool(value)
        if not value:
            self._cancel_slice()
        elif not self._held:
            self._schedule_slice(self.kernel.now)

    # ------------------------------------------------------------------ time

    def time_of(self, k: int) -> int:
        """The instant of core machine-cycle boundary ``k``."""
        if self._base is None:
            return self._boot_t
        n = k - self._base
        return self.clock.time_of_cycle(n) if n >= 0 else self._boot_t  # before the boot's end: its instant

    def cycle_at_or_after(self, t_ps: int) -> int:
        base = self._base or 0
        return (self.clock.cycles_at(t_ps - 1) + 1 if t_ps > 0 else 0) + base

    def cycle_at_or_before(self, t_ps: int) -> int:
        return self.clock.cycles_at(t_ps) + (self._base or 0)

    # ------------------------------------------------------------------ power

    def power_on(self, t_ps: int = 0, *, already_running: bool = True) -> int:
        """Boot the firmware. ``already_running``: switched on before t (the bench's start at
        a PPS edge): the boot runs until the firmware first waits, its traffic at ``t_ps``."""
        self._boot_t = t_ps
        self._base = None
        core = self.core
        if self.debug is not None:
            self.debug.hold_at_reset()
        if already_running:
            while core.cycle < BOOT_LIMIT_MACHINE_CYCLES:
                r = self._run_core(BOOT_LIMIT_MACHINE_CYCLES)
                if r.status in ("idle", "wait", "powerdown"):
                    break
            self._base = core.cycle - (self.clock.cycles_at(t_ps - 1) + 1 if t_ps > 0 else 0)
        else:
            self._base = core.cycle - (self.clock.cycles_at(t_ps - 1) + 1 if t_ps > 0 else 0)
        self._running = True
        self._schedule_slice(self.kernel.now)
        return t_ps

    def reset(self, t_ps: int, boot_ps: int) -> None:
        """Brown-out or watchdog reset at t: the MCU is held until t + boot_ps, then boots."""
        self.resets += 1
        if self._running and not self._held:
            self._catch_up(t_ps)
        self._bank_statistics()
        self._cancel_slice()
        self._held = True
        self._rdy_fall_at = None
        self._frame.clear()
        self._started_single = False
        self.core.reset()
        self._rx_due = -1
        self._disarm_vector()
        self._pins_reset(max(t_ps, self.adc.last_activity_ps))
        self.kernel.schedule(max(t_ps + boot_ps, self.kernel.now), self._boot_after_reset, self.resets)

    def _boot_after_reset(self, n: int) -> None:
        if n != self.resets:  # a later reset restarted the hold
            return
        self._held = False
        t = self.kernel.now
        self._base = self.core.cycle - (self.clock.cycles_at(t - 1) + 1 if t > 0 else 0)
        self._schedule_slice(t)

    def _pins_reset(self, t: int) -> None:
        # the port latches are 0xFF after reset: /CS, SCLK, DIN, /RESET high
        self.pins.drive(t, cs=1, sclk=1, din=1, reset_n=1)
        self._rdy_level = 1
        self._dout = 1

    def _bank_statistics(self) -> None:
        st = self.core.stats()
        self._prior["instructions"] += st["instructions"]
        self._prior["machine_cycles"] += st["machine_cycles"]
        self._prior["idle"] += st["idle_cycles"] + st["wait_skipped_cycles"]
        for name, v in self._counters_now().items():
            self._counters_prior[name] += v
        self._merge_latency(st["irq_latency_machine_cycles"])
        self._stack_max = max(self._stack_max, st["stack_max_bytes"])

    def _merge_latency(self, lat: dict) -> None:
        for src, d in lat.items():
            cur = self._latency.setdefault(src, [0, 0.0, None, None])
            cur[0] += d["count"]
            cur[1] += d["mean"] * d["count"]
            cur[2] = d["min"] if cur[2] is None else min(cur[2], d["min"])
            cur[3] = d["max"] if cur[3] is None else max(cur[3], d["max"])

    # ------------------------------------------------------------------ running

    def _run_core(self, until: int, *, stop_when_waiting: bool = True):  # noqa: ANN202 - the core's RunResult
        try:
            dbg = self.debug
            if dbg is not None:
                dbg.poll()
                if dbg.stepping:
                    return self._step_core(until, stop_when_waiting)
            r = self._run(until, stop_when_waiting)
            if dbg is not None and dbg.stepping and not self._reset_requested:
                return self._step_core(until, stop_when_waiting)
            return r
        except Mcs51Fault as fault:
            self._running = False
            raise InertialFirmwareFault(fault, self.time_of(fault.cycle)) from None

    def _run(self, until: int, stop_when_waiting: bool):  # noqa: ANN202 - the core's RunResult
        """``core.run`` through the breakpoints: the board's own at the serial vector (a start
        handler to note), gdb's (the bench waits while gdb looks). Returns early, with status
        "breakpoint", when gdb asked for a step or a reset."""
        core, dbg = self.core, self.debug
        r = core.run(until, stop_when_waiting=stop_when_waiting)
        while r.status == "breakpoint":
            if core.pc == SERIAL_VECTOR:
                self._serial_vector()
            if dbg is not None and dbg.is_breakpoint(core.pc):
                dbg.breakpoint()  # the bench waits here until gdb lets the core go
                if self._reset_requested or dbg.stepping:
                    return r
            r = core.run(until, stop_when_waiting=stop_when_waiting)
        return r

    def _step_core(self, until: int, stop_when_waiting: bool):  # noqa: ANN202 - the core's RunResult
        """One instruction at a time while gdb steps or watches (the same trace as run()).

        An instruction (or the interrupt LCALL) that would end past ``until`` is left to
        :meth:`_run`, which stops before it, so no input is ever applied late; a core that
        idles or waits is run as a run would (its waiting skipped, nothing executes)."""
        core, dbg = self.core, self.debug
        while dbg.stepping and not self._reset_requested:
            if core.idle:
                # idle up to the event that ends it (it applies one cycle after it is due)
                nxt = core.next_event_in()
                if nxt is None or core.cycle + nxt + 1 > until:
                    return self._run(until, stop_when_waiting)
                self._run(core.cycle + nxt + 1, False)
                continue
            if core.cycle + max(CYCLES[core.read_code(core.pc, 1)[0]], 2) > until:
                return self._run(until, stop_when_waiting)
            r = core.step()
            if r is not None and r.status != "breakpoint":
                # waiting, nothing executed: as run() would, up to the core's next internal
                # event inside this slice, or the slice ends here
                nxt = r.next_event_in
                if nxt is None or core.cycle + nxt + 1 > until:
                    return self._run(until, stop_when_waiting)
                self._run(core.cycle + nxt + 1, False)
                continue
            if core.pc == SERIAL_VECTOR:
                self._serial_vector()  # the board's own breakpoint there, as run() would stop on it
            dbg.after_instruction()
        if self._reset_requested:
            return core.run(core.cycle, stop_when_waiting=True)
        return self._run(until, stop_when_waiting)

    def _cancel_slice(self) -> None:
        if self._slice_event is not None:
            Kernel.cancel(self._slice_event)
            self._slice_event = None

    def _schedule_slice(self, t: int) -> None:
        self._cancel_slice()
        self._slice_event = self.kernel.schedule(max(t, self.kernel.now), self._slice)

    def _advance(self, limit: int) -> object:
        """Run the core to ``limit`` or until it waits; None when it is at ``limit`` already."""
        if self.core.cycle >= limit:
            return None
        return self._run_core(limit)

    def _slice(self) -> None:
        self._slice_event = None
        if not self._running or self._held:
            return
        nxt = self.kernel.peek()
        if nxt is None or (self.end_ps is not None and nxt > self.end_ps):
            nxt = self.end_ps  # nothing is asked of the core after the run's end
        limit = self.cycle_at_or_before(nxt) if nxt is not None else self.core.cycle + BOOT_LIMIT_MACHINE_CYCLES
        r = self._advance(limit)
        if self._reset_requested:  # monitor reset, from gdb: now, as the reset pin would
            self._reset_requested = False
            self.reset(self.kernel.now, 0)
            return
        if r is None or r.status in ("limit", "breakpoint"):
            # the next kernel event comes first: resume after it
            if nxt is not None and (self.end_ps is None or nxt < self.end_ps):
                self._schedule_slice(nxt)
            return
        # waiting, with nothing internal due before the next kernel event (the fall of /RDY
        # is queued in the core): wake at its next internal event; an input arriving first
        # wakes it (receive)
        if r.next_event_in is not None:
            k = self.core.cycle + r.next_event_in
            t = self.time_of(k)
            if t <= self.kernel.now:
                # due already, but an event at this very instant limited the slice: taking it
                # needs the poll cycle and the 2-cycle LCALL past it. Waking again now would
                # livelock with a board that also waits at this instant (the ARM7's slice);
                # wake when the entry is done (the core lags, inputs catch it up exactly)
                t = self.time_of(k + 3)
            self._schedule_slice(t)

    def _catch_up(self, t_ps: int) -> None:
        """Bring the core to the instant ``t_ps`` (now): skip its idle cycles, or run it."""
        target = self.cycle_at_or_after(t_ps)
        if self.core.cycle < target:
            self._run_core(target, stop_when_waiting=False)

    # ------------------------------------------------------------------ inputs

    def receive(self, t_ps: int, byte: int, flags: int) -> None:
        """A byte from the board's UART receiver (mid-stop-bit): into the core's serial port."""
        s = self.serial
        s.bytes_in += 1
        if flags & FE:
            s.framing_errors += 1
        if not self._running or self._held:
            return
        self._catch_up(t_ps)
        k = max(self.cycle_at_or_after(t_ps), self.core.cycle)
        self.core.deliver_serial(byte, k, 0 if flags & FE else 1)
        self._rx_due = k
        if not self._vector_armed:
            self._vector_armed = True
            self.core.add_breakpoint(SERIAL_VECTOR)
        self._schedule_slice(self.kernel.now)

    # ------------------------------------------------------------------ outputs

    def _port_write(self, port: int, value: int, k: int) -> None:
        # only P1 is watched (__init__): port is 1
        pins = self.pins
        before = pins.bytes_transferred
        was_selected = not pins.cs
        cs = (value >> 3) & 1
        pins.drive_at(k, self.time_of, cs, value & 1, (value >> 1) & 1, (value >> 4) & 1)
        dout = pins.dout
        if dout != self._dout:
            self._dout = dout
            self.core.set_pin(1, 2, dout, k)
        if was_selected and cs:
            # /CS rose: the transaction is over; what it did to /RDY shows now (a read of a
            # data register clears its channel's bit, a mode write starts or stops a scan)
            self._cs_toggles = True
            if self._bytes_since_rdy:
                self._bytes_since_rdy = 0
                self._after_spi_byte(self.time_of(k), k)
        elif pins.bytes_transferred != before:
            if self._cs_toggles:
                self._bytes_since_rdy += 1
            else:  # a firmware that keeps /CS low: after every byte
                self._after_spi_byte(self.time_of(k), k)

    def _after_spi_byte(self, t: int, k: int) -> None:
        """The chip took a byte at t (core boundary k): /RDY's level now, and its next fall
        queued in the core at its machine cycle; a byte that moves or removes that fall
        cancels the queued one (counted in rdy_stale_edges)."""
        adc = self.adc
        fall = self._rdy_fall_at
        current = 1 if fall is not None and k < fall else self._rdy_level
        if fall is not None and k >= fall:
            self._rdy_fall_at = fall = None
        low = adc.rdy_is_low(t)
        want = 0 if low else 1
        if want != current:
            self.core.set_pin(3, 2, want, k)
        self._rdy_level = want
        if not low:
            t_low = adc.next_rdy_low_after(t)
            k_low = None if t_low is None else max(self.cycle_at_or_after(t_low), k)
            if fall is not None and k_low != fall:
                # the chip no longer falls then: a rise queued at the same cycle cancels the
                # queued fall (the core applies a cycle's pin changes together)
                self.core.set_pin(3, 2, 1, fall)
                self.rdy_stale_edges += 1
                self._rdy_fall_at = None
                self._rdy_level = 1
            if k_low is not None and k_low != self._rdy_fall_at:
                self.core.set_pin(3, 2, 0, k_low)
                self._rdy_fall_at = k_low
                self._rdy_level = 0
        converting = adc.mode == Mode.CONTINUOUS
        if converting and not self._converting:
            self._set_begin_ps = t  # the mode write that starts a set's scan
        self._converting = converting

    def _adc_read(self, t: int, address: int) -> None:
        if Reg.DATA <= address < Reg.CH_ZS_CAL:
            ch = address - Reg.DATA
            conv = self.adc.latest_conversion(ch)
            self._read_centroids[ch] = 0 if conv is None else conv.centroid_ps

    def _serial_tx(self, byte: int, k_written: int, k_start: int | None, bit_cycles: int | None) -> None:
        t = self.time_of(k_start if k_start is not None else k_written)
        t = max(t, self.kernel.now)
        frame = self._frame
        if not frame:
            if byte != SYNC[0]:
                self.frames_bad += 1
                self.tx.write(byte, at_ps=t)
                return
            self._frame_write_ps = self.time_of(k_written)
        frame.append(byte)
        self.tx.write(byte, at_ps=t)
        if len(frame) == 2 and frame[1] != SYNC[1]:
            self.frames_bad += 1
            frame.clear()
            return
        if len(frame) == FRAME_LENGTH:
            data = bytes(frame)
            frame.clear()
            try:
                decoded = decode_frame(data)
            except FrameError:
                self.frames_bad += 1
                return
            self._frame_sent(decoded, self.tx.last_end_ps)

    def _frame_sent(self, frame: SampleSetFrame, end_ps: int) -> None:
        s16 = frame.sequence
        unwrapped = s16 if self._seq16 is None else self._last_sequence + ((s16 - self._seq16) & 0xFFFF)
        self._seq16 = s16
        self._last_sequence = unwrapped
        self.sequence = unwrapped + 1
        rec = SetRecord(
            sequence=unwrapped,
            frame=frame,
            begin_ps=self._set_begin_ps,
            centroids_ps=tuple(self._read_centroids.get(ch, 0) for ch in self.cfg.channels),  # type: ignore[arg-type]
            cycle_start_ps=self._cycle_start_ps,
            frame_write_ps=self._frame_write_ps,
            frame_end_ps=end_ps,
        )
        for listener in self.on_set:
            listener(rec)

    def _disarm_vector(self) -> None:
        if self._vector_armed and self.debug is None:  # under gdb it stays (gdb may share it)
            self._vector_armed = False
            self.core.remove_breakpoint(SERIAL_VECTOR)

    def _serial_vector(self) -> None:
        """The core is at the serial vector: a start handler begins if RI and SBUF = start."""
        core = self.core
        if not core.read_sfr(SCON) & RI:
            if core.cycle >= self._rx_due:
                # the byte delivered last was taken (or lost): no RI until the next one, so no
                # entry until then can be a start handler
                self._disarm_vector()
            return
        if core.read_sfr(SBUF) != START_CHAR:
            return
        t = self.time_of(core.cycle)
        if self.cfg.sync_mode == "single" and self._started_single:
            return
        if self._converting:
            return  # mid-set: the firmware finishes the set first (rule finish)
        self._started_single = True
        self._cycle_start_ps = t
        for listener in self.cycle_start_listeners:
            listener(t)

    # ------------------------------------------------------------------ figures

    def _counters_now(self) -> dict[str, int]:
        if not self._bundled_layout:
            return dict.fromkeys(COUNTER_ADDRESSES, 0)
        ram = self.core.read_iram(0x1A, 6)
        return {name: ram[a - 0x1A] | (ram[a - 0x1A + 1] << 8) for name, a in COUNTER_ADDRESSES.items()}

    def _counter(self, name: str) -> int:
        return self._counters_prior[name] + self._counters_now()[name]

    @property
    def starts_received(self) -> int:
        return self._counter("starts_received")

    @property
    def mid_cycle_starts(self) -> int:
        return self._counter("mid_cycle_starts")

    @property
    def free_run_entries(self) -> int:
        return self._counter("free_run_entries")

    @property
    def busy_machine_cycles(self) -> int:
        st = self.core.stats()
        total = self._prior["machine_cycles"] + st["machine_cycles"] - (self._base or 0)
        idle = self._prior["idle"] + st["idle_cycles"] + st["wait_skipped_cycles"]
        return max(0, total - idle)

    def summary(self, elapsed_ps: int) -> dict:
        """summary.json's ``inertial_cpu`` (docs/CONTRACT.md) up to ``elapsed_ps``."""
        if self._running and not self._held and self.kernel.now >= elapsed_ps:
            self._catch_up(elapsed_ps)
        st = self.core.stats()
        instructions = self._prior["instructions"] + st["instructions"]
        cycles = self._prior["machine_cycles"] + st["machine_cycles"]
        idle = self._prior["idle"] + st["idle_cycles"] + st["wait_skipped_cycles"]
        lat = {k: list(v) for k, v in self._latency.items()}
        for src, d in st["irq_latency_machine_cycles"].items():
            cur = lat.setdefault(src, [0, 0.0, None, None])
            cur[0] += d["count"]
            cur[1] += d["mean"] * d["count"]
            cur[2] = d["min"] if cur[2] is None else min(cur[2], d["min"])
            cur[3] = d["max"] if cur[3] is None else max(cur[3], d["max"])
        return {
            "executed": "instructions",
            "instructions": int(instructions),
            "machine_cycles": int(cycles),
            "idle_fraction": round(idle / cycles, 6) if cycles else None,
            "irq_latency_machine_cycles": {
                src.lower(): {"min": v[2], "mean": round(v[1] / v[0], 4), "max": v[3]}
                for src, v in sorted(lat.items()) if v[0]
            },
            "stack_max_bytes": int(max(self._stack_max, st["stack_max_bytes"])),
        }
