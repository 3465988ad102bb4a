"""Firmware images for the boards' instruction-level cores: finding, reading, configuring.

``inertial_board.firmware`` (and ``nav.firmware``) is ``"model"``, ``"bundled"`` or a path.
This module turns the last two into a :class:`CodeImage`:

* ``"bundled"``: ``firmware/images/inertial.ihx``, built from ``firmware/inertial/`` by
  ``firmware/build.sh`` and shipped in the package ``emulator.firmware_images``.
* a path: relative to the scenario file (the loader makes it absolute, see
  :func:`resolve_firmware_path`).

Intel HEX (:func:`read_intel_hex`): records ``:LLAAAATT<data>CC``; data (00), end of file
(01), extended segment (02) and linear (04) addresses; start addresses (03, 05) are
ignored. The image must fit the 8051's 64 KiB code space, records may not overlap, and
the file must end with an end-of-file record. Any fault is a :class:`FirmwareImageError`
naming the file and the line of the record.

The configuration block (docs/firmware.md): the bundled firmware reads its build-time
configuration (what :class:`firmware_model.inertial.InertialFirmwareConfig` holds for the
model) from 24 bytes at code address 0x1FE0 that begin with ``b"IF\\x01"``.
:func:`configure_inertial` writes the scenario's values there; an image without that
block (a user's own firmware) is run as it is.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from emulator.errors import ApiArgumentError, FirmwareImageError, FirmwareImageNotFoundError

__all__ = [
    "CODE_SPACE",
    "CONFIG_ADDRESS",
    "CodeImage",
    "InertialConfigBlock",
    "bundled_image_path",
    "configure_inertial",
    "load_inertial_image",
    "read_intel_hex",
    "resolve_firmware_path",
]

CODE_SPACE = 0x10000
CONFIG_ADDRESS = 0x1FE0
CONFIG_MAGIC = b"IF\x01"
CONFIG_LENGTH = 24
_HEX_ALLOWED = "an Intel HEX record ':LLAAAATT' + data + checksum, in hexadecimal digits"


@dataclass(frozen=True)
class CodeImage:
    """A code-space image: 64 KiB (0xFF where nothing is programmed) and the programmed
    ranges as sorted, non-overlapping [start, end) pairs."""

    name: str
    code: bytes
    ranges: tuple[tuple[int, int], ...]

    def contains(self, address: int) -> bool:
        return any(a <= address < b for a, b in self.ranges)

    @property
    def size(self) -> int:
        return sum(b - a for a, b in self.ranges)

    def patched(self, address: int, data: bytes) -> "CodeImage":
        """The image with ``data`` written at ``address`` (inside a programmed range)."""
        end = address + len(data)
        if not any(a <= address and end <= b for a, b in self.ranges):
            raise ApiArgumentError(f"{self.name}: 0x{address:04X}..0x{end - 1:04X} is not programmed in the image")
        code = bytearray(self.code)
        code[address:end] = data
        return CodeImage(self.name, bytes(code), self.ranges)


def _error(label: str, line: int | None, problem: str, value: object = None, allowed: str = _HEX_ALLOWED) -> FirmwareImageError:
    return FirmwareImageError(problem, allowed, file=label, position=None if line is None else f"line {line}", value=value)


def read_intel_hex(path: str | Path, label: str | None = None) -> CodeImage:
    """Read an Intel HEX file into a :class:`CodeImage`; ``label`` names it in messages."""
    label = str(path) if label is None else label
    try:
        data = Path(path).read_bytes()
    except FileNotFoundError:
        raise FirmwareImageNotFoundError("no such file", "an Intel HEX file", file=label, value=label) from None
    except OSError as err:
        raise FirmwareImageNotFoundError(f"cannot be read ({err.strerror or err})", "a readable Intel HEX file",
                                         file=label, value=label) from None
    try:
        text = data.decode("ascii")
    except UnicodeDecodeError as err:
        line = data.count(b"\n", 0, err.start) + 1
        raise _error(label, line, f"byte {data[err.start]:#04x} is not ASCII text") from None
    code = bytearray(b"\xff" * CODE_SPACE)
    spans: list[tuple[int, int, int]] = []  # (start, end, line)
    base = 0
    ended_at: int | None = None
    lines = text.splitlines()
    for n, raw in enumerate(lines, start=1):
        rec = raw.strip()
        if not rec:
            continue
        if ended_at is not None:
            raise _error(label, n, f"a record after the end-of-file record of line {ended_at}", rec[:20])
        if not rec.startswith(":"):
            raise _error(label, n, f"{rec[:20]!r} does not start with ':'", rec[:20])
        body = rec[1:]
        if len(body) % 2 or any(c not in "0123456789abcdefABCDEF" for c in body):
            raise _error(label, n, "the record is not an even number of hexadecimal digits", rec[:20])
        b = bytes.fromhex(body)
        if len(b) < 5:
            raise _error(label, n, f"a record of {len(b)} bytes is too short (5 at least)", rec[:20])
        count, addr, kind = b[0], (b[1] << 8) | b[2], b[3]
        if len(b) != count + 5:
            raise _error(label, n, f"the byte count says {count} data bytes, the record has {len(b) - 5}", rec[:20])
        if sum(b) & 0xFF:
            want = (-sum(b[:-1])) & 0xFF
            raise _error(label, n, f"checksum 0x{b[-1]:02X} does not match the record (0x{want:02X})", rec[:20])
        payload = b[4:-1]
        if kind == 0x00:
            start = base + addr
            end = start + count
            if end > CODE_SPACE:
                raise _error(label, n, f"data at 0x{start:X}..0x{end - 1:X} lies outside the 64 KiB code space", rec[:20])
            for s0, e0, line0 in spans:
                if start < e0 and s0 < end:
                    raise _error(label, n, f"data at 0x{start:04X}..0x{end - 1:04X} overlaps line {line0}", rec[:20])
            spans.append((start, end, n))
            code[start:end] = payload
        elif kind == 0x01:
            ended_at = n
        elif kind == 0x02:
            if count != 2:
                raise _error(label, n, "an extended segment address record carries 2 bytes", rec[:20])
            base = ((payload[0] << 8) | payload[1]) << 4
        elif kind == 0x04:
            if count != 2:
                raise _error(label, n, "an extended linear address record carries 2 bytes", rec[:20])
            base = ((payload[0] << 8) | payload[1]) << 16
        elif kind in (0x03, 0x05):
            pass  # start address: the 8051 starts at 0
        else:
            raise _error(label, n, f"record type 0x{kind:02X} is not an Intel HEX type", rec[:20],
                         "record types 00 (data), 01 (end of file), 02, 03, 04, 05")
    if ended_at is None:
        raise _error(label, len(lines) or 1, "the file has no end-of-file record (':00000001FF')")
    if not spans:
        raise _error(label, ended_at, "the image holds no data")
    merged: list[tuple[int, int]] = []
    for s0, e0, _ in sorted(spans):
        if merged and merged[-1][1] == s0:
            merged[-1] = (merged[-1][0], e0)
        else:
            merged.append((s0, e0))
    return CodeImage(label, bytes(code), tuple(merged))


def _source_images_dir() -> Path:
    return Path(__file__).resolve().parent.parent / "firmware" / "images"


def bundled_image_path(board: str, suffix: str = ".ihx") -> Path:
    """The bundled image of ``board`` ("inertial", or "nav" with suffix ".elf"): in the
    installed package ``emulator.firmware_images``, or firmware/images/ of a source tree."""
    name = f"{board}{suffix}"
    try:
        entry = resources.files("emulator.firmware_images") / name
        if entry.is_file():
            return Path(str(entry))
    except ModuleNotFoundError:
        pass
    return _source_images_dir() / name


def resolve_firmware_path(value: str, scenario_file: str | None) -> str:
    """``value`` as the loader stores it: 'model' and 'bundled' as they are, a relative path
    made absolute against the scenario file's folder (the current folder when the scenario
    is no file: a mapping or a bundled name)."""
    if value in ("model", "bundled"):
        return value
    p = Path(value).expanduser()
    if not p.is_absolute():
        base = Path(scenario_file).parent if scenario_file and Path(scenario_file).is_file() else Path.cwd()
        p = base / p
    return str(p.resolve())


def load_inertial_image(value: str) -> CodeImage:
    """The image ``inertial_board.firmware`` names ('bundled' or an absolute path)."""
    if value == "model":
        raise ApiArgumentError("inertial_board.firmware = 'model' names no image")
    if value == "bundled":
        return read_intel_hex(bundled_image_path("inertial"), "bundled inertial firmware (firmware/images/inertial.ihx)")
    return read_intel_hex(value)


@dataclass(frozen=True)
class InertialConfigBlock:
    """The values of the firmware's configuration block (docs/firmware.md, 0x1FE0)."""

    single_sync: bool
    sets_per_cycle: int
    ticks_per_set: int
    tick_machine_cycles: int
    guard_machine_cycles: int
    channels: tuple[int, int, int, int]
    ranges: tuple[int, int, int, int]
    chop: bool
    fw: int
    rdyfn: int
    resolution_bits: int
    clamp: bool

    def encode(self) -> bytes:
        mode_bits = (0x02 if self.resolution_bits == 24 else 0) | (0x01 if self.clamp else 0)
        out = bytes([
            *CONFIG_MAGIC, CONFIG_LENGTH,
            1 if self.single_sync else 0, self.sets_per_cycle, self.ticks_per_set,
            *self.tick_machine_cycles.to_bytes(2, "big"), *self.guard_machine_cycles.to_bytes(2, "big"),
            *self.channels, *self.ranges,
            (0x80 if self.chop else 0) | self.fw, self.rdyfn, mode_bits, 0, 0,
        ])
        if len(out) != CONFIG_LENGTH:  # pragma: no cover - the layout above is fixed
            raise AssertionError(len(out))
        return out


def configure_inertial(image: CodeImage, block: InertialConfigBlock) -> CodeImage:
    """``image`` with its configuration block set to ``block``; an image without the block
    (no ``IF\\x01`` at 0x1FE0) is returned unchanged."""
    at = CONFIG_ADDRESS
    if not image.contains(at) or image.code[at:at + len(CONFIG_MAGIC)] != CONFIG_MAGIC:
        return image
    return image.patched(at, block.encode())


def firmware_symbols(board: str, value: str):  # noqa: ANN201 - emulator.symbols.Symbols
    """The symbols of ``value`` (``inertial_board.firmware`` or ``nav.firmware``: 'model',
    'bundled' or a path) for ``board`` ("inertial" or "nav"): the ELF's, or SDCC's .cdb/.map
    beside a HEX image; empty for the model or an image without them."""
    from emulator.symbols import Symbols, load_symbols

    if value == "model":
        return Symbols()
    if value == "bundled":
        return load_symbols(bundled_image_path("inertial") if board == "inertial" else bundled_image_path("nav", ".elf"))
    return load_symbols(Path(value))


def load_nav_image(value: str):  # noqa: ANN201 - emulator.hw.arm7.image.Image
    """The ELF image ``nav.firmware`` names ('bundled': firmware/images/nav.elf, or an
    absolute path), read and checked: every loadable section inside the LPC2368's memory
    map and no instruction the ARM7TDMI lacks. Any fault is one :class:`FirmwareImageError`
    line naming the file (a missing file: :class:`FirmwareImageNotFoundError`)."""
    from emulator.hw.arm7.errors import Arm7ImageError
    from emulator.hw.arm7.image import check_instructions, load_elf
    from emulator.hw.lpc23xx.soc import LPC2368_MAP

    if value == "model":
        raise ApiArgumentError("nav.firmware = 'model' names no image")
    path = bundled_image_path("nav", ".elf") if value == "bundled" else Path(value)
    label = "bundled navigation firmware (firmware/images/nav.elf)" if value == "bundled" else str(path)
    if not path.is_file():
        raise FirmwareImageNotFoundError("no such file", "an existing ELF file", file=label)
    st = path.stat()
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    cached = _NAV_IMAGES.get(key)
    if cached is not None:
        return cached
    try:
        image = load_elf(path, LPC2368_MAP)
        check_instructions(image)
    except Arm7ImageError as exc:
        problem = str(exc)
        if problem.startswith(f"{path}: "):
            problem = problem[len(f"{path}: "):]
        raise FirmwareImageError(problem, "a 32-bit ARM ELF for the LPC2368 (ARMv4T code)", file=label) from None
    _NAV_IMAGES.clear()  # one image kept: the scenario loader's check and the board share it
    _NAV_IMAGES[key] = image
    return image


#: the last ELF read and checked, by (path, mtime, size): the loader checks the image when it
#: reads the scenario, the board loads it to run (the check's disassembly costs 0.1 s)
_NAV_IMAGES: dict = {}
