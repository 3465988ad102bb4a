"""The ARM7TDMI-S core: Unicorn executes, this module counts the cycles and takes exceptions.

CPU model
    Unicorn (QEMU's ARM front end) is started with ``UC_CPU_ARM_TI925T``: the TI925T is an
    ARMv4T core (ARM9TDMI family), the only ARMv4T model Unicorn offers (SA1100/SA1110 are
    ARMv4 without Thumb; ARM926 and later are ARMv5TE and would execute CLZ, BLX, LDRD, ...).
    Its instruction set is the ARM7TDMI's: ARM and Thumb, no ARMv5 instructions. Its cp15 is
    never reached because every coprocessor instruction is refused (see :mod:`.isa`).

Cycles (see :mod:`.isa` for the table)
    Counted per basic block: the first time Unicorn enters a block (a translation block:
    straight-line code up to a branch) it is decoded once and its cost when every
    condition passes is cached. The block hook adds that cost before the block runs. Exact
    corrections, where an operand or a condition decides:

    * a conditional instruction in the middle of a block, and every multiply (m from the
      multiplier operand), get a code hook on that one address: it reads CPSR (or Rs) and
      adds the difference;
    * the last instruction of a block, when it is a conditional branch (or the block simply
      ends without a branch), is resolved by where execution goes next: at the next block's
      hook, if that block starts at the fall-through address, the branch was not taken.

    ``reference=True`` instead costs every instruction in a code hook over all of memory:
    slow, independent of the block logic, used by the tests to check the fast path.

Memory wait states (an approximation, stated here and in the docs)
    Code and literal pools in flash behind the LPC23xx MAM: every instruction is one fetch;
    the first instruction of a block entered by a jump (a taken branch, a PC write, an
    exception entry) is a non-sequential fetch, every other one sequential; a PC-relative
    load from flash is one more non-sequential flash read. :meth:`set_flash_wait` gives the
    wait states of the two kinds (from MAMCR/MAMTIM). SRAM, the fast GPIO and the
    peripherals count no wait states. Loads through a register pointing into flash (tables
    read as data) are not charged a flash wait.

Interrupts and the run loop
    :meth:`run` executes until the cycle count reaches a budget (checked at block starts:
    the block in progress completes, so the stop lands at most one block past it) or until
    :meth:`request_stop`; it resumes exactly where it stopped. :meth:`enter_exception` takes
    IRQ or FIQ between blocks with the ARM7TDMI's entry: SPSR_<mode> = CPSR, the mode's
    banked R13/R14, LR = next instruction + 4 (ARM and Thumb alike), I set (and F for FIQ),
    T cleared, PC = 0x18 / 0x1C, 2S + 1N cycles. SWI is taken the same way (LR = next
    instruction, vector 0x08). An undefined instruction, a prefetch or data abort, a write
    to flash and a peripheral's refusal end the run with an :class:`Arm7Fault`.

Compiled hooks
    The block hook and the fix-up hooks also exist in C (``_hooks.c``, built by ``pip
    install``) and run compiled where they are built: the cycle state (``cycles``,
    ``instructions``, ``budget``, the pending fall-through) lives in one ctypes block both
    read, the block costs this module computes are copied into a table the C block hook
    looks up, and everything but the common case (a block not analysed yet, a partial run, a
    precise stop) goes to the Python hook. The Python hooks are the reference:
    ``INSFIL_PURE=1`` selects them, and they run where the module is not built (a one-line
    notice from ``insfil run``) and in ``reference`` mode. Both count the same cycles (tests/test_arm7_hooks.py).
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable
from operator import attrgetter
from typing import Protocol

from unicorn import (
    UC_ARCH_ARM,
    UC_ERR_FETCH_PROT,
    UC_ERR_FETCH_UNMAPPED,
    UC_ERR_INSN_INVALID,
    UC_ERR_READ_PROT,
    UC_ERR_READ_UNMAPPED,
    UC_ERR_WRITE_PROT,
    UC_ERR_WRITE_UNMAPPED,
    UC_HOOK_BLOCK,
    UC_HOOK_CODE,
    UC_HOOK_INTR,
    UC_HOOK_MEM_INVALID,
    UC_HOOK_MEM_READ,
    UC_HOOK_MEM_WRITE,
    UC_MEM_FETCH_PROT,
    UC_MEM_FETCH_UNMAPPED,
    UC_MEM_WRITE_PROT,
    UC_MEM_WRITE_UNMAPPED,
    UC_MODE_ARM,
    UC_PROT_EXEC,
    UC_PROT_READ,
    UC_PROT_ALL,
    Uc,
    UcError,
)
from unicorn import arm_const as A
from unicorn.unicorn_py3 import unicorn as _ucpy

from emulator.hw.arm7.errors import (
    Arm7Error,
    Arm7Fault,
    Arm7UsageError,
    DataAbortFault,
    FlashWriteFault,
    PeripheralFault,
    PrefetchAbortFault,
    UndefinedInstructionFault,
)
from emulator.hw.arm7.isa import AL, COND_PASS, InsnCost, decode_arm, decode_thumb, disassemble, multiplier_m
from emulator.hw.native import load_extension, note_unusable

__all__ = ["Arm7Core", "MmioDevice", "MmioRefused", "MODE_NAMES", "IRQ", "FIQ"]

MODE_NAMES = {0x10: "user", 0x11: "fiq", 0x12: "irq", 0x13: "svc", 0x17: "abort", 0x1B: "undefined", 0x1F: "system"}
IRQ = "irq"
FIQ = "fiq"
_T_BIT = 0x20
_I_BIT = 0x80
_F_BIT = 0x40
_NEVER = 0xFFFFFFF0  # emu_start's "until": an address firmware never reaches (the VIC's last word)
_REG = [getattr(A, f"UC_ARM_REG_R{i}") for i in range(13)] + [A.UC_ARM_REG_SP, A.UC_ARM_REG_LR, A.UC_ARM_REG_PC]
_CPSR = A.UC_ARM_REG_CPSR
_PC = A.UC_ARM_REG_PC
# The hot hooks go to the C library directly (ctypes): the binding's per-call wrappers and
# its register-class lookup cost several microseconds a call, more than the work.
_uclib = _ucpy.uclib
_CODE_CB = _ucpy.HOOK_CODE_CFUNC


_TABLE_BITS = 16            # slots of the C block hook's cost table (a power of two)
_TABLE_FILL = 3 << (_TABLE_BITS - 2)   # at most 3/4 full; blocks beyond go to the Python hook


class _State(ctypes.Structure):
    """The cycle state the C hooks and this module share (the layout of ``State`` in _hooks.c)."""

    _fields_ = [
        ("cycles", ctypes.c_int64), ("instructions", ctypes.c_int64), ("budget", ctypes.c_int64),
        ("pending_fall", ctypes.c_int64), ("pending_delta", ctypes.c_int64),
        ("suffix_key", ctypes.c_int64), ("partial", ctypes.c_int64), ("precise_stops", ctypes.c_int64),
        ("mask", ctypes.c_int64), ("keys", ctypes.c_void_p), ("vals", ctypes.c_void_p),
        ("uch", ctypes.c_void_p), ("emu_stop", ctypes.c_void_p), ("reg_read", ctypes.c_void_p),
        ("fallback", ctypes.c_void_p), ("cpsr_id", ctypes.c_int64), ("cond_pass", ctypes.c_uint8 * 256),
        ("hits", ctypes.c_int64), ("misses", ctypes.c_int64),
    ]


class _PyState:
    """The same fields as :class:`_State` as plain attributes: the Python hooks' state where
    no C hook shares it (attribute access several times cheaper than a ctypes field)."""

    __slots__ = ("cycles", "instructions", "budget", "pending_fall", "pending_delta", "suffix_key",
                 "partial", "precise_stops", "hits", "misses")

    def __init__(self) -> None:
        for name in self.__slots__:
            setattr(self, name, 0)


class _Fix(ctypes.Structure):
    """One fix-up hook's data (``Fix`` in _hooks.c)."""

    _fields_ = [("st", ctypes.c_void_p), ("cond", ctypes.c_int64), ("fail", ctypes.c_int64),
                ("reg", ctypes.c_int64), ("is_signed", ctypes.c_int64)]


_HOOKS: list = []   # [(block hook address, fix hook address) or None], decided once a process


def compiled_hooks_available() -> bool:
    """True when the compiled cycle hooks (``_hooks.c``) are built and ``INSFIL_PURE`` is not
    set. Where they are not built the Python hooks run (the same cycles, slower) and
    :func:`emulator.hw.native.notices` has a line saying so."""
    if not _HOOKS:
        got = None
        mod = load_extension("emulator.hw.arm7._hooks", "the ARM7 core's compiled cycle hooks")
        if mod is not None:
            block, fix, size = mod.addresses()
            if size == ctypes.sizeof(_State):
                got = (block, fix)
            else:                         # a stale build of another layout: not used
                note_unusable("emulator.hw.arm7._hooks",
                              f"the ARM7 core's compiled cycle hooks are stale (State {size} bytes, core.py's "
                              f"{ctypes.sizeof(_State)}; pip install . rebuilds them); the Python hooks ran instead")
        _HOOKS.append(got)
    return _HOOKS[0] is not None


def _state_field(name: str, doc: str) -> property:
    """An Arm7Core attribute kept in its shared cycle state ``_st`` (see :class:`_State`)."""

    def put(self: "Arm7Core", v: int) -> None:
        setattr(self._st, name, v)

    return property(attrgetter("_st." + name), put, doc=doc)   # (attrgetter: the read path in C)


def _table_slot(key: int) -> int:
    return (key ^ (key >> 32) ^ (key >> 17)) & ((1 << _TABLE_BITS) - 1)   # as slot_of() in _hooks.c


def _no_op_mem_hook(_h: object, _access: int, _address: int, _size: int, _value: int, _ud: object) -> None:
    return None


class MmioRefused(Arm7Error):
    """Raised by a peripheral model for an access it refuses; the core turns it into a
    :class:`PeripheralFault` with the PC, mode and cycle."""


class MmioDevice(Protocol):
    """A memory-mapped block: offsets from its base, sizes 1, 2 or 4 bytes."""

    def read(self, offset: int, size: int) -> int: ...

    def write(self, offset: int, size: int, value: int) -> None: ...


class Arm7Core:
    """ARM7TDMI-S on Unicorn with ARM7TDMI cycle accounting (see the module docstring).

    ``time_of_cycle`` maps the core's cycle count to simulated time (ps) for fault
    messages; the board supplies it (its CCLK follows the PLL).
    """

    def __init__(self, *, reference: bool = False, time_of_cycle: Callable[[int], int] | None = None,
                 precise_stops: bool = False, compiled: bool | None = None) -> None:
        uc = Uc(UC_ARCH_ARM, UC_MODE_ARM)
        uc.ctl_set_cpu_model(A.UC_CPU_ARM_TI925T)
        self.uc = uc
        self.reference = reference
        self.time_of_cycle = time_of_cycle or (lambda c: 0)
        if compiled and not compiled_hooks_available():
            raise Arm7UsageError("compiled=True, but the compiled hooks are not built (or INSFIL_PURE is set)")
        if compiled and reference:
            raise Arm7UsageError("the reference mode costs every instruction in Python: compiled=True does not apply")
        #: the block and fix-up hooks run compiled (``_hooks.c``); the cycles are the same
        self.compiled = (compiled_hooks_available() and not reference) if compiled is None else compiled
        st: _State | _PyState
        self._table_n = 0
        if self.compiled:
            st = self._st = _State()
            self._keys = (ctypes.c_int64 * (1 << _TABLE_BITS))(*([-1] * (1 << _TABLE_BITS)))
            self._vals = (ctypes.c_int64 * (4 << _TABLE_BITS))()
            st.mask = (1 << _TABLE_BITS) - 1
            st.keys = ctypes.addressof(self._keys)
            st.vals = ctypes.addressof(self._vals)
            st.cpsr_id = _CPSR
            for cond in range(16):
                for flags in range(16):
                    st.cond_pass[cond * 16 + flags] = 1 if COND_PASS[cond][flags] else 0
        else:
            st = self._st = _PyState()
        st.suffix_key = -1
        self._suffix_py: dict[int, int] = {}
        self._suffix_of: dict[int, dict[int, int]] = {}  # block key -> its suffix table (C path)
        self._fixes: list[_Fix] = []
        self._flash: list[tuple[int, int]] = []  # (start, end) of flash regions
        self._regions: list[tuple[int, int, str]] = []
        self._blocks: dict[int, tuple] = {}  # key -> (cost, count, fallthrough, delta, suffix by address)
        self._decoded: dict[int, tuple[InsnCost, bool]] = {}  # address -> (cost, thumb)
        self._fix: dict[int, tuple[int, int, int, bool]] = {}  # address -> (cond, fail delta, Rs reg id, signed)
        self._hooked: set[int] = set()
        self._flush: list[tuple[int, int]] = []
        self._restart = False
        #: stop at the instruction that reaches the budget, not at the end of its block
        #: (a count-limited run of the block's first instructions, retranslated for it):
        #: interrupts are then taken at instruction boundaries (up to the multiplier's and
        #: failed conditions' corrections, which the static prefix cannot know), as on the
        #: ARM7TDMI. Off by default: it costs a retranslation per slice (3-9x slower runs)
        self.precise_stops = precise_stops
        self._partial_k = 0
        self._partial_count = 0
        self._partial_size = 0
        st.pending_fall = -1  # fall-through address of the last block, or -1
        self._fault: Arm7Fault | None = None
        self._mem_fault: tuple[int, int, int] | None = None
        self._ws_seq = 0
        self._ws_nonseq = 0
        self._prev_jump = True  # reference mode: was the last instruction a jump (next fetch N)
        self._ref_cost_base = 0
        self.exceptions_taken = {IRQ: 0, FIQ: 0, "swi": 0}
        self._uch = uc._uch
        self._reg_buf = ctypes.c_uint32()
        self._reg_ref = ctypes.byref(self._reg_buf)
        self._c_reg_read = _uclib.uc_reg_read
        self._c_emu_stop = _uclib.uc_emu_stop
        self._raw_callbacks: list[object] = []
        if self.compiled:
            assert isinstance(st, _State)
            st.uch = self._uch
            st.emu_stop = ctypes.cast(self._c_emu_stop, ctypes.c_void_p).value
            st.reg_read = ctypes.cast(self._c_reg_read, ctypes.c_void_p).value
            fallback = _CODE_CB(self._on_block_raw)
            self._raw_callbacks.append(fallback)
            st.fallback = ctypes.cast(fallback, ctypes.c_void_p).value
            self._c_hook(UC_HOOK_BLOCK, _HOOKS[0][0], ctypes.addressof(st))
        else:
            self._raw_hook(UC_HOOK_BLOCK, self._on_block_raw)
        uc.hook_add(UC_HOOK_INTR, self._on_intr)
        uc.hook_add(UC_HOOK_MEM_INVALID, self._on_mem_invalid)
        if reference:
            uc.hook_add(UC_HOOK_CODE, self._on_insn_reference)

    def _raw_hook(self, htype: int, fn: Callable[[object, int, int, object], None], begin: int = 1, end: int = 0) -> None:
        """A code/block hook straight on the C library: ``fn(handle, address, size, user_data)``;
        it must not raise (ctypes would print and drop the exception)."""
        fptr = _CODE_CB(fn)
        handle = _ucpy.uc_hook_h()
        status = _uclib.uc_hook_add(self._uch, ctypes.byref(handle), htype, fptr, ctypes.c_void_p(0),
                                    ctypes.c_uint64(begin), ctypes.c_uint64(end))
        if status != 0:
            raise UcError(status)
        self._raw_callbacks.append(fptr)

    def _c_hook(self, htype: int, address: int, user_data: int, begin: int = 1, end: int = 0) -> None:
        """A hook whose callback is a C function of _hooks.c, with ``user_data`` its state."""
        handle = _ucpy.uc_hook_h()
        status = _uclib.uc_hook_add(self._uch, ctypes.byref(handle), htype, ctypes.c_void_p(address),
                                    ctypes.c_void_p(user_data), ctypes.c_uint64(begin), ctypes.c_uint64(end))
        if status != 0:
            raise UcError(status)

    # the cycle state, in the block the C hooks share (plain attributes to every caller)
    cycles = _state_field("cycles", "Core clock cycles since reset (the figure every timing derives from).")
    instructions = _state_field(
        "instructions", "Instructions executed (a failed condition counts: the ARM7TDMI spends 1S on it).")
    budget = _state_field("budget", "The cycle count at which run() stops (checked at block starts).")

    @property
    def precise_stops(self) -> bool:
        return bool(self._st.precise_stops)

    @precise_stops.setter
    def precise_stops(self, v: bool) -> None:
        self._st.precise_stops = 1 if v else 0

    @property
    def _suffix(self) -> dict[int, int]:
        k = self._st.suffix_key
        return self._suffix_py if k < 0 else self._suffix_of[k]

    @_suffix.setter
    def _suffix(self, v: dict[int, int]) -> None:
        self._suffix_py = v
        self._st.suffix_key = -1

    def _table_put(self, key: int, info: tuple) -> None:
        """A block's cost into the C hook's table (slot_of() in _hooks.c; linear probing)."""
        if not self.compiled:
            return
        self._suffix_of[key] = info[4]
        keys, i = self._keys, _table_slot(key)
        while keys[i] != -1 and keys[i] != key:
            i = (i + 1) & ((1 << _TABLE_BITS) - 1)
        if keys[i] == -1:
            if self._table_n >= _TABLE_FILL:
                return                    # full: this block stays with the Python hook
            self._table_n += 1
        v = self._vals
        v[4 * i], v[4 * i + 1], v[4 * i + 2], v[4 * i + 3] = info[0], info[1], info[2], info[3]
        keys[i] = key                     # the key last: the entry is whole when it is found

    def _table_reset(self) -> None:
        """After ``_blocks`` lost entries: the C table made again from what is left."""
        if not self.compiled:
            return
        ctypes.memset(self._keys, 0xFF, ctypes.sizeof(self._keys))   # every key -1
        self._table_n = 0
        for key, info in self._blocks.items():
            self._table_put(key, info)

    def hook_stats(self) -> dict[str, int]:
        """Blocks the C block hook costed itself, and those it gave to the Python hook."""
        return {"compiled_blocks": self._st.hits, "python_blocks": self._st.misses}

    def _rr(self, reg: int) -> int:
        """Read a 32-bit register through the C library (the fast path)."""
        self._c_reg_read(self._uch, reg, self._reg_ref)
        return self._reg_buf.value

    def _stop(self) -> None:
        self._c_emu_stop(self._uch)

    # ------------------------------------------------------------------ memory

    def map_flash(self, base: int, size: int, image: bytes = b"") -> None:
        """Read/execute memory (a store into it is a :class:`FlashWriteFault`)."""
        self.uc.mem_map(base, size, UC_PROT_READ | UC_PROT_EXEC)
        if image:
            self.uc.mem_write(base, bytes(image))
        self._flash.append((base, base + size))
        self._regions.append((base, base + size, "flash"))

    def map_ram(self, base: int, size: int, image: bytes = b"") -> None:
        self.uc.mem_map(base, size, UC_PROT_ALL)
        if image:
            self.uc.mem_write(base, bytes(image))
        self._regions.append((base, base + size, "ram"))

    def write_memory(self, address: int, data: bytes) -> None:
        """Load bytes into mapped memory (an image's sections; flash included)."""
        self.uc.mem_write(address, bytes(data))
        gone = [k for k in self._blocks if address <= (k & 0xFFFFFFFF) < address + len(data)]
        for key in gone:
            del self._blocks[key]
        if gone:
            self._table_reset()

    def read_memory(self, address: int, size: int) -> bytes:
        return bytes(self.uc.mem_read(address, size))

    def map_mmio(self, base: int, size: int, device: MmioDevice) -> None:
        """Memory-mapped registers: every access calls ``device.read`` / ``device.write``."""
        read, write = device.read, device.write

        # straight on the C library, as the block hook (Unicorn's Python wrapper would add two
        # calls an access): a callback must not raise, so an error stops the run and run()
        # raises it, as Unicorn's wrapper would have
        def on_read(_handle: object, offset: int, sz: int, _ud: object) -> int:
            try:
                return read(offset, sz)
            except MmioRefused as exc:
                self._refused(base + offset, str(exc))
            except BaseException as exc:  # noqa: BLE001 - re-raised by run()
                self._callback_error(exc)
            return 0

        def on_write(_handle: object, offset: int, sz: int, value: int, _ud: object) -> None:
            try:
                write(offset, sz, value)
            except MmioRefused as exc:
                self._refused(base + offset, str(exc))
            except BaseException as exc:  # noqa: BLE001 - re-raised by run()
                self._callback_error(exc)

        read_fptr = _ucpy.MMIO_READ_CFUNC(on_read)
        write_fptr = _ucpy.MMIO_WRITE_CFUNC(on_write)
        status = _uclib.uc_mmio_map(self._uch, base, size, read_fptr, None, write_fptr, None)
        if status != 0:
            raise UcError(status)
        self._raw_callbacks += [read_fptr, write_fptr]
        self._regions.append((base, base + size, "mmio"))
        # a memory hook on the region makes Unicorn keep the PC exact at each access there,
        # so access_cycle() can date the access to its instruction (the hook does nothing)
        fptr = _ucpy.HOOK_MEM_ACCESS_CFUNC(_no_op_mem_hook)
        handle = _ucpy.uc_hook_h()
        status = _uclib.uc_hook_add(self._uch, ctypes.byref(handle), UC_HOOK_MEM_READ | UC_HOOK_MEM_WRITE, fptr,
                                    ctypes.c_void_p(0), ctypes.c_uint64(base), ctypes.c_uint64(base + size - 1))
        if status != 0:
            raise UcError(status)
        self._raw_callbacks.append(fptr)

    def access_cycle(self) -> int:
        """Inside a peripheral access: the core cycle of the accessing instruction's data
        cycle (the block's cost is charged at its start; the rest of the block is taken off)."""
        if self.reference:
            return self.cycles
        return self.cycles - self._suffix.get(self._rr(_PC), 0)

    def _refused(self, address: int, detail: str) -> None:
        if self._fault is None:
            self._fault = self._make_fault(PeripheralFault, f"0x{address:08X}: {detail}", self.uc.reg_read(_PC))
        self.uc.emu_stop()

    def in_flash(self, address: int) -> bool:
        for lo, hi in self._flash:
            if lo <= address < hi:
                return True
        return False

    @property
    def flash_wait_states(self) -> tuple[int, int]:
        """(sequential, non-sequential) wait states of a flash read, as :meth:`set_flash_wait` set them."""
        return self._ws_seq, self._ws_nonseq

    def set_flash_wait(self, sequential: int, non_sequential: int) -> None:
        """Wait states of a sequential / non-sequential flash read (from the MAM's mode and MAMTIM)."""
        if (sequential, non_sequential) != (self._ws_seq, self._ws_nonseq):
            self._ws_seq = sequential
            self._ws_nonseq = non_sequential
            self._blocks.clear()
            self._table_reset()

    # ------------------------------------------------------------------ registers

    def reg(self, n: int) -> int:
        return self._rr(_REG[n])

    def set_reg(self, n: int, value: int) -> None:
        self.uc.reg_write(_REG[n], value & 0xFFFFFFFF)

    @property
    def cpsr(self) -> int:
        return self._rr(_CPSR)

    @property
    def pc(self) -> int:
        return self._rr(_PC)

    @property
    def mode(self) -> str:
        return MODE_NAMES.get(self.cpsr & 0x1F, f"mode 0x{self.cpsr & 0x1F:02X}")

    @property
    def thumb(self) -> bool:
        return bool(self.cpsr & _T_BIT)

    def reset(self, pc: int = 0) -> None:
        """The ARM7TDMI's reset: SVC mode, IRQ and FIQ masked, ARM state, PC = 0."""
        self.uc.reg_write(_CPSR, 0xD3)
        self.uc.reg_write(_PC, pc)
        self._st.pending_fall = -1
        self._prev_jump = True

    def add_block_listener(self, fn: Callable[[int, int], None]) -> Callable[[], None]:
        """Call ``fn(address, cycles)`` as each basic block begins (``cycles``: the count
        before the block's own cost is added or after, one block's worth at most). For
        observers (the VCD trace's ``pc_function``): nothing is added unless asked, so the
        cost is only theirs. Unicorn's translated blocks are flushed so that every block
        calls it; the cycle counts do not depend on translation (the cost cache is keyed by
        block address and size), so a run with a listener counts the same cycles. Returns
        a callable that removes the listener."""

        def on_block(_uc: object, address: int, _size: int, _ud: object) -> None:
            fn(address, self.cycles)

        handle = self.uc.hook_add(UC_HOOK_BLOCK, on_block)
        self.uc.ctl_flush_tb()

        def remove() -> None:
            self.uc.hook_del(handle)
            self.uc.ctl_flush_tb()

        return remove

    # ------------------------------------------------------------------ running

    def request_stop(self) -> None:
        """Stop at the next block boundary (an interrupt became pending, the core idles)."""
        self.budget = self.cycles

    def run(self, budget: int) -> int:
        """Execute until ``cycles >= budget`` (checked at block starts) or a stop request;
        returns the cycles executed. Raises :class:`Arm7Fault` when the firmware faults."""
        start = self.cycles
        self.budget = budget
        uc = self.uc
        while self.cycles < self.budget and self._fault is None:
            self._restart = False
            cpsr = self._rr(_CPSR)
            pc = self._rr(_PC) | (1 if cpsr & _T_BIT else 0)
            count = 0
            if self._partial_k:
                # Unicorn enforces a count only in blocks translated under it: retranslate
                # the block for this run and again after it
                count = self._partial_count
                self._st.partial = 1
                lo = pc & ~1
                uc.ctl_remove_cache(lo, lo + self._partial_size)
            try:
                uc.emu_start(pc, _NEVER, 0, count)
            except UcError as exc:
                self._fault = self._fault or self._translate(exc)
            if count:
                uc.ctl_remove_cache(lo, lo + self._partial_size)
            if self._flush:
                for lo, hi in self._flush:
                    uc.ctl_remove_cache(lo, hi)
                self._flush.clear()
            if not self._restart:
                break
        if self._fault is not None:
            raise self._fault
        return self.cycles - start

    def _callback_error(self, exc: BaseException) -> None:
        """An exception inside a raw callback: kept (the first), the run stopped; run() raises it."""
        if self._fault is None:
            self._fault = exc  # type: ignore[assignment]
        self._c_emu_stop(self._uch)

    def _on_block_raw(self, _handle: object, address: int, size: int, _ud: object) -> None:
        # the hot path in pure mode: one call per executed block (keep it short); with the
        # compiled hooks, the C block hook calls it for every block it does not cost itself
        st = self._st
        try:
            if st.pending_fall >= 0:
                if address == st.pending_fall:
                    st.cycles += st.pending_delta
                st.pending_fall = -1
            cycles = st.cycles
            if cycles >= st.budget:
                self._c_emu_stop(self._uch)
                return
            info = self._blocks.get((size << 32) | address)
            if info is None:
                if self.reference:
                    return
                info = self._analyze(self.uc, address, size)
                if info is None:  # hooks added: run the block again, retranslated
                    self._c_emu_stop(self._uch)
                    self._restart = True
                    return
            cost = info[0]
            if st.partial:  # a count-limited run of the block's first instructions
                st.partial = 0
                k, self._partial_k = self._partial_k, 0
                ends, addrs, before = info[5], info[6], info[8]
                done = ends[k - 1]
                st.cycles = cycles + done
                st.instructions += k
                self._suffix = {a: done - c - 1 for a, c in before.items()}
                if k < len(addrs):
                    st.pending_fall = addrs[k]  # the rest of the block follows sequentially
                    st.pending_delta = info[9]
                return
            if cycles + cost > st.budget and st.precise_stops and info[1] > 1:
                # the block would cross the budget: run only the instructions that reach it
                ends, stops = info[5], info[7]
                need = st.budget - cycles
                k = 1
                while ends[k - 1] < need or not stops[k - 1]:
                    k += 1
                if k < len(ends):
                    self._partial_k = k
                    self._partial_size = size
                    self._partial_count = k - sum(1 for x in stops[:k] if not x)
                    self._c_emu_stop(self._uch)
                    self._restart = True
                    return
            count, fall, delta, self._suffix = info[1], info[2], info[3], info[4]
            st.cycles = cycles + cost
            st.instructions += count
            if fall >= 0:
                st.pending_fall = fall
                st.pending_delta = delta
        except BaseException as exc:  # noqa: BLE001 - a ctypes callback must not raise: stop, re-raise after
            if self._fault is None:
                self._fault = exc  # type: ignore[assignment]
            self._c_emu_stop(self._uch)

    def _decode_at(self, uc: Uc, address: int, thumb: bool, limit: int) -> InsnCost:
        got = self._decoded.get(address)
        if got is not None and got[1] == thumb:
            return got[0]
        if thumb:
            half = int.from_bytes(uc.mem_read(address, 2), "little")
            nxt = int.from_bytes(uc.mem_read(address + 2, 2), "little") if address + 2 < limit else None
            cost = decode_thumb(half, address, nxt)
        else:
            cost = decode_arm(int.from_bytes(uc.mem_read(address, 4), "little"), address)
        if cost.unsupported:
            code = bytes(uc.mem_read(address, cost.size))
            text = disassemble(code, address, thumb)
            self._fault = self._make_fault(
                UndefinedInstructionFault, f"{text} ({code[::-1].hex()}): {cost.unsupported}", address, thumb=thumb
            )
            uc.emu_stop()
        self._decoded[address] = (cost, thumb)
        return cost

    def _analyze(self, uc: Uc, address: int, size: int) -> tuple | None:
        """Cost of the block at ``address`` when every condition passes; hooks where the
        cost depends on a condition or an operand (None: hooks were added, run it again)."""
        thumb = bool(uc.reg_read(_CPSR) & _T_BIT)
        end = address + size
        flash = self.in_flash(address)
        ws_s, ws_n = (self._ws_seq, self._ws_nonseq) if flash else (0, 0)
        cost = ws_n
        count = 0
        added = False
        a = address
        last: InsnCost | None = None
        before: dict[int, int] = {}
        ends: list[int] = []  # cost after each instruction
        addrs: list[int] = []
        stops: list[bool] = []  # whether Unicorn can stop after it (not inside the Thumb BL pair)
        while a < end:
            insn = self._decode_at(uc, a, thumb, end)
            if self._fault is not None:
                return (0, 0, -1, 0, {}, [0], [address], [True], {}, 0)
            before[a] = cost + (ws_s if a != address else 0)
            cost += insn.cycles
            if a != address:
                cost += ws_s
            if insn.literal and flash:
                cost += ws_n
            count += 1
            ends.append(cost)
            addrs.append(a)
            stops.append(not (thumb and insn.size == 2 and (int.from_bytes(uc.mem_read(a, 2), "little") >> 11) == 0b11110))
            is_last = a + insn.size >= end
            last = insn
            fail = 1 - insn.cycles - (ws_n if insn.literal and flash else 0)
            if insn.writes_pc and is_last:
                fail += ws_s - ws_n  # the fall-through fetch is sequential
                # (the conditional PC write resolves itself here; no fall-through delta below)
            # a conditional instruction costing 1S either way (most data processing) needs no hook
            needs_fix = insn.mul_rs >= 0 or (
                insn.conditional and fail != 0
                and not (is_last and insn.branch_target >= 0 and insn.branch_target != end)
            )
            if needs_fix and a not in self._hooked:
                reg = _REG[insn.mul_rs] if insn.mul_rs >= 0 else -1
                self._fix[a] = (insn.cond, fail, reg, insn.mul_signed)
                if self.compiled:
                    fix = _Fix(ctypes.addressof(self._st), insn.cond, fail, reg, 1 if insn.mul_signed else 0)
                    self._fixes.append(fix)
                    self._c_hook(UC_HOOK_CODE, _HOOKS[0][1], ctypes.addressof(fix), begin=a, end=a)
                else:
                    self._raw_hook(UC_HOOK_CODE, self._on_fix, begin=a, end=a)
                self._hooked.add(a)
                added = True
            a += insn.size
        if added:
            self._flush.append((address, end))
            return None
        assert last is not None
        if not last.writes_pc:
            fall, delta = end, ws_s - ws_n  # straight on: the next block's first fetch is sequential
        elif last.conditional and last.branch_target >= 0 and last.branch_target != end:
            fall, delta = end, 1 - last.cycles + ws_s - ws_n  # not taken: 1S, sequential fetch
        else:
            fall, delta = -1, 0
        # cycles from each instruction's first data cycle (its second: 1 after its start) to the block's end
        suffix = {a: cost - c - 1 for a, c in before.items()}
        info = (cost, count, fall, delta, suffix, ends, addrs, stops, before, ws_s - ws_n)
        self._blocks[(size << 32) | address] = info
        self._table_put((size << 32) | address, info)
        return info

    def _on_fix(self, _handle: object, address: int, size: int, _ud: object) -> None:
        cond, fail, reg, signed = self._fix[address]
        if cond != AL and not COND_PASS[cond][self._rr(_CPSR) >> 28]:
            self._st.cycles += fail
            return
        if reg >= 0:
            self._st.cycles += multiplier_m(self._rr(reg), signed)

    def _on_insn_reference(self, uc: Uc, address: int, size: int, _ud: object) -> None:
        """Reference mode: one instruction's exact cost, from scratch."""
        cpsr = uc.reg_read(_CPSR)
        thumb = bool(cpsr & _T_BIT)
        insn = self._decode_at(uc, address, thumb, address + 4)
        if self._fault is not None:
            return
        flash = self.in_flash(address)
        cycles = (self._ws_nonseq if self._prev_jump else self._ws_seq) if flash else 0
        if thumb and size == 4:  # Unicorn runs the BL pair as one: its first half is 1S
            cycles += 1 + (self._ws_seq if flash else 0)
            self.instructions += 1
            insn = decode_thumb(int.from_bytes(uc.mem_read(address + 2, 2), "little"), address + 2)
        self.instructions += 1
        if insn.conditional and not COND_PASS[insn.cond][cpsr >> 28]:
            self.cycles += cycles + 1
            self._prev_jump = False
            return
        cycles += insn.cycles
        if insn.literal and flash:
            cycles += self._ws_nonseq
        if insn.mul_rs >= 0:
            cycles += multiplier_m(uc.reg_read(_REG[insn.mul_rs]), insn.mul_signed)
        self.cycles += cycles
        self._prev_jump = insn.writes_pc

    # ------------------------------------------------------------------ exceptions

    def enter_exception(self, kind: str) -> int:
        """Take IRQ or FIQ now (between blocks); returns the entry's cycles (2S + 1N)."""
        uc = self.uc
        cpsr = uc.reg_read(_CPSR)
        pc = uc.reg_read(_PC)
        if kind == FIQ:
            mode, vector, mask = 0x11, 0x1C, _I_BIT | _F_BIT
        elif kind == IRQ:
            mode, vector, mask = 0x12, 0x18, _I_BIT
        else:
            raise Arm7UsageError(f"not an exception the core takes from outside: {kind!r}")
        uc.reg_write(_CPSR, (cpsr & ~0x3F) | mode | mask)
        uc.reg_write(A.UC_ARM_REG_SPSR, cpsr)
        uc.reg_write(A.UC_ARM_REG_LR, (pc + 4) & 0xFFFFFFFF)
        uc.reg_write(_PC, vector)
        self._st.pending_fall = -1
        self._prev_jump = True
        cost = 3
        self.cycles += cost
        self.exceptions_taken[kind] += 1
        return cost

    def _on_intr(self, uc: Uc, intno: int, _ud: object) -> None:
        pc = uc.reg_read(_PC)
        if intno == 2:  # SWI: LR_svc = the next instruction, SVC mode, IRQ masked, ARM state
            cpsr = uc.reg_read(_CPSR)
            uc.reg_write(_CPSR, (cpsr & ~0x3F) | 0x13 | _I_BIT)
            uc.reg_write(A.UC_ARM_REG_SPSR, cpsr)
            uc.reg_write(A.UC_ARM_REG_LR, pc)
            uc.reg_write(_PC, 0x08)
            self._prev_jump = True
            self.exceptions_taken["swi"] += 1
            return
        cls, what = {
            1: (UndefinedInstructionFault, "the core took the undefined-instruction trap"),
            3: (PrefetchAbortFault, "prefetch abort"),
            4: (DataAbortFault, "data abort"),
        }.get(intno, (UndefinedInstructionFault, f"exception {intno} (not an ARM7TDMI exception)"))
        if self._fault is None:
            self._fault = self._make_fault(cls, what, pc)
        uc.emu_stop()

    def _on_mem_invalid(self, uc: Uc, access: int, address: int, size: int, value: int, _ud: object) -> bool:
        self._mem_fault = (access, address, uc.reg_read(_PC))
        return False

    def _translate(self, exc: UcError) -> Arm7Fault:
        uc = self.uc
        pc = uc.reg_read(_PC)
        access, address = -1, -1
        if self._mem_fault is not None:
            access, address, pc = self._mem_fault
            self._mem_fault = None
        err = exc.errno
        if err in (UC_ERR_FETCH_UNMAPPED, UC_ERR_FETCH_PROT) or access in (UC_MEM_FETCH_UNMAPPED, UC_MEM_FETCH_PROT):
            target = address if address >= 0 else pc
            return self._make_fault(PrefetchAbortFault, f"instruction fetch from unmapped address 0x{target:08X}", target)
        if err == UC_ERR_WRITE_PROT or access == UC_MEM_WRITE_PROT:
            return self._make_fault(FlashWriteFault, f"store to flash address 0x{address:08X}", pc)
        if err in (UC_ERR_READ_UNMAPPED, UC_ERR_WRITE_UNMAPPED, UC_ERR_READ_PROT) or access >= 0:
            kind = "store to" if access in (UC_MEM_WRITE_UNMAPPED,) or err == UC_ERR_WRITE_UNMAPPED else "load from"
            return self._make_fault(DataAbortFault, f"{kind} unmapped address 0x{address:08X}", pc)
        if err == UC_ERR_INSN_INVALID:
            thumb = self.thumb
            code = bytes(uc.mem_read(pc, 2 if thumb else 4))
            text = disassemble(code, pc, thumb)
            return self._make_fault(UndefinedInstructionFault, f"{text} ({code[::-1].hex()})", pc)
        return self._make_fault(UndefinedInstructionFault, f"the emulator stopped: {exc}", pc)

    def _make_fault(self, cls: type[Arm7Fault], detail: str, pc: int, *, thumb: bool | None = None) -> Arm7Fault:
        cpsr = self.uc.reg_read(_CPSR)
        state = "thumb" if (cpsr & _T_BIT if thumb is None else thumb) else "arm"
        mode = MODE_NAMES.get(cpsr & 0x1F, f"mode 0x{cpsr & 0x1F:02X}")
        return cls(detail, pc=pc, mode=mode, state=state, cycle=self.cycles, time_ps=self.time_of_cycle(self.cycles))
