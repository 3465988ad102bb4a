"""The navigation board on the ARM7TDMI-S core: ``nav.firmware`` = "bundled" or an ELF path.

The LPC2368 (``emulator.hw.lpc23xx``) runs the image on the bench's navigation crystal;
its UARTs sit on the wires the model's would: UART0 receives the GPS receiver's NMEA,
UART1 sends "start" on the link and receives the inertial frames, UART2 is the host port
(both directions); the PPS line drives CAP1.0 (P1.18), captured by TIMER1.

Configuration: an image with the bundled firmware's ``.nav_config`` block (ELF symbol
``nav_config``) gets it patched from the scenario before the run, with
``emulator.config.navconfig`` (``values_from_bench``, ``pack``), and its ``.ekf_config``
block (``nav_ekf_config``) likewise (``ekf_words``, ``pack_ekf``), exactly as the model is
configured. An image without them runs as it is.

What the bench learns: the host stream (UART2's characters, decoded with
``protocol.host.HostFrameDecoder``) gives the assigned times of the sets (InertialSet
frames, for the sync metric), the fixes and the solutions; the core gives the
``nav_cpu`` figures (instructions, cycles, idle fraction, interrupt latency per VIC
source, the deepest stack, EKF step cycles from the P0.20/P0.21 markers).
"""

from __future__ import annotations

from typing import Any

from emulator.firmware import load_nav_image
from emulator.hw.arm7.errors import Arm7Fault
from emulator.hw.lpc23xx.soc import Lpc2368
from emulator.hw.uart import Frame
from protocol import host as hp

__all__ = ["NavCoreBoard", "navconfig_module"]

START_BYTE = 0x53


def navconfig_module():  # noqa: ANN201 - the installed module emulator.config.navconfig
    """The `.nav_config` / `.ekf_config` layouts (:mod:`emulator.config.navconfig`; installed, so a
    non-editable install patches the bundled image too)."""
    from emulator.config import navconfig

    return navconfig


def _raise(fault: Exception) -> None:
    raise fault


class NavCoreBoard:
    """The LPC2368 with the image, wired into a :class:`emulator.bench.Bench`."""

    def __init__(self, bench: Any) -> None:
        s = bench.scenario
        self.bench = bench
        image = load_nav_image(s.nav.firmware)
        self.soc = soc = Lpc2368(bench.kernel, bench.nav_xtal, image, name="nav", check=False)
        self.image = image
        self._counters_layout: tuple | None = None  # (address, size, {field: offset}), () if none
        self.configured = False
        if image.symbols.get("nav_config") is not None:
            nc = navconfig_module()
            soc.core.write_memory(image.symbols["nav_config"], nc.pack(nc.values_from_bench(bench)))
            if image.symbols.get("nav_ekf_config") is not None:
                soc.core.write_memory(image.symbols["nav_ekf_config"], nc.pack_ekf(nc.ekf_words(bench)))
            self.configured = True
        # the model's receivers leave the wires: the core's UARTs take them when configured
        for wire in (bench.gps_wire, bench.up_wire, getattr(bench, "host_in_wire", None)):
            if wire is not None:
                wire.receiver = None
        soc.uarts[0].attach(None, bench.gps_wire)
        soc.uarts[1].attach(bench.down_wire, bench.up_wire)
        soc.uarts[2].attach(bench.host_wire, getattr(bench, "host_in_wire", None))
        soc.attach_pps(bench.pps)
        self.host_decoder = hp.HostFrameDecoder()
        self.messages: list[tuple[int, hp.HostMessage]] = []  # (end of the last byte, message)
        self.keep_messages = True
        self.start_instants: list[int] = []
        self.host_bytes = 0
        self.sets = 0
        self.solutions = 0
        self.fixes = 0
        self.message_listeners: list = []
        #: the last Status message the firmware sent (its own counters), if any
        self.last_status: hp.Status | None = None
        bench.host_wire.listeners.append(self._host_char)
        bench.down_wire.listeners.append(self._link_char)
        bench.notes.append(
            "nav.firmware: the navigation board ran on the ARM7 core; sync, nav_cpu, gps.fixes (GpsFix messages) "
            "and the ekf block are measured from it (its host stream: the NavSolutions against the truth at their "
            "set times); link.frames_*, sync.sets_lost, sync.sets_duplicated and gps.nmea_* are the firmware's "
            "own counters read from its RAM (by the ELF's DWARF; without it, from its last Status message, null "
            "when it sent none), link.framing_errors the LPC2368's UART1; the ekf block's "
            "fixed_vs_float, saturations, cpu_load_percent, mean_nis and consistency are null: the stream does "
            "not carry the float64 shadow, the saturation count, the innovations or the cross covariance"
        )

    def start(self) -> None:
        # powered on before time 0, as the models are: time 0's PPS edge finds it idling.
        # A fault while booting ends the run at time 0, inside the run (status "error").
        try:
            self.soc.start(booted=True)
        except Arm7Fault as fault:
            self.bench.kernel.schedule(self.bench.kernel.now, _raise, fault, priority=-100)

    def _link_char(self, frame: Frame) -> None:
        if frame.byte == START_BYTE:
            self.start_instants.append(frame.start_ps)

    def _host_char(self, frame: Frame) -> None:
        self.host_bytes += 1
        for msg in self.host_decoder.feed(bytes((frame.byte,))):
            if isinstance(msg, hp.InertialSet):
                self.sets += 1
            elif isinstance(msg, hp.NavSolution):
                self.solutions += 1
            elif isinstance(msg, hp.GpsFix):
                self.fixes += 1
            elif isinstance(msg, hp.Status):
                self.last_status = msg
            if self.keep_messages:
                self.messages.append((frame.end_ps, msg))
            for fn in self.message_listeners:
                fn(frame.end_ps, msg)

    def firmware_counters(self) -> dict[str, int] | None:
        """The firmware's own counters now, read from its RAM as a debugger would: the
        ``struct nav_counters`` member ``c`` of its ``nav`` state (firmware/nav/navcore.h), its
        layout from the image's DWARF. None for an image without that variable or its debug
        information (a user's ELF built another way). Counted since the firmware's start, as
        the model's counters are (a host ``reset`` command zeroes the Status message's, not
        these)."""
        if self._counters_layout is None:
            base = self.image.symbols.get("nav")
            self._counters_layout = (None if base is None else _counters_layout(self.image.path, base)) or ()
        if not self._counters_layout:
            return None
        address, size, fields = self._counters_layout
        raw = self.soc.core.read_memory(address, size)
        return {name: int.from_bytes(raw[off:off + 4], "little") for name, off in fields.items()}

    def busy_cycles(self) -> int:
        """CCLK cycles the CPU was not idle, from time 0 to now."""
        total, idle = self.soc.cycle_counts()
        return total - idle

    def max_irq_latency_us(self) -> float:
        """The longest interrupt latency so far (any VIC source), in microseconds; 0 if none."""
        worst = self.soc.max_irq_latency_cycles()
        return 0.0 if worst is None else worst / self.soc.cclk_hz() * 1e6

    def link_receiver_errors(self) -> tuple[int, int]:
        """(framing errors, overruns) of UART1's receiver, the link from the inertial board."""
        fifo = self.soc.uarts[1].rx_fifo
        return (0, 0) if fifo is None else (fifo.framing_errors, fifo.overruns)

    def nav_cpu_summary(self) -> dict[str, Any]:
        """summary.json's executed figures of ``nav_cpu``."""
        st = self.soc.stats()
        steps = [v for v in st["markers"].values()]
        count = sum(v["count"] for v in steps)
        mean = sum(v["mean"] * v["count"] for v in steps) / count if count else None
        peak = max((v["max"] for v in steps), default=None)
        return {
            "executed": "instructions",
            "instructions": st["instructions"],
            "cycles": st["cycles"],
            "idle_fraction": round(st["idle_fraction"], 6),
            "irq_latency_cycles": {k: {"min": v["min"], "mean": round(v["mean"], 3), "max": v["max"]}
                                   for k, v in st["irq_latency_cycles"].items()},
            "stack_max_bytes": st["stack_max_bytes"],
            "ekf_cycles_per_step": {"mean": None if mean is None else round(mean, 1), "max": peak},
        }


def _counters_layout(path: str, base: int) -> tuple[int, int, dict[str, int]] | None:
    """(address, size, {field: byte offset}) of ``nav.c`` (a ``struct nav_counters`` of 32-bit
    members) for the variable ``nav`` at ``base`` in the ELF at ``path``, from its DWARF;
    None where it lacks them or the layout is not that."""
    from elftools.common.exceptions import ELFError
    from elftools.elf.elffile import ELFFile

    try:
        with open(path, "rb") as fh:
            elf = ELFFile(fh)
            if not elf.has_dwarf_info():
                return None
            member_c = counters = None
            for cu in elf.get_dwarf_info().iter_CUs():
                for die in cu.get_top_DIE().iter_children():
                    if die.tag != "DW_TAG_structure_type" or "DW_AT_name" not in die.attributes:
                        continue
                    name = die.attributes["DW_AT_name"].value
                    members = {m.attributes["DW_AT_name"].value.decode(): m for m in die.iter_children()
                               if m.tag == "DW_TAG_member" and "DW_AT_data_member_location" in m.attributes}
                    if name == b"nav_core" and "c" in members:
                        member_c = members["c"].attributes["DW_AT_data_member_location"].value
                    elif name == b"nav_counters":
                        counters = (die.attributes["DW_AT_byte_size"].value,
                                    {k: m.attributes["DW_AT_data_member_location"].value for k, m in members.items()})
                if member_c is not None and counters is not None:
                    break
    except (OSError, ELFError, KeyError, AttributeError):
        return None
    if member_c is None or counters is None or not isinstance(member_c, int):
        return None
    size, fields = counters
    if not all(isinstance(off, int) and off + 4 <= size for off in fields.values()):
        return None
    return base + member_c, size, fields
