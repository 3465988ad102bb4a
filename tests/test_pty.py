"""Pty endpoints (emulator.host.pty) and the wall-clock pacing loop (emulator.host.pacing).

The pty tests open the slave as a client would (pyserial through the symlink, or a bare
os.open where pyserial's own input flush would hide what is being checked). The pacing
tests drive the loop with a fake clock, so they check the byte timing exactly and take
no wall time; the wall-clock bounds live in tests/test_serve.py.
"""

from __future__ import annotations

import os
import re
import stat
import termios
import time
from collections.abc import Callable, Sequence
from fractions import Fraction
from pathlib import Path
from typing import Any

import pytest
import serial

from emulator.host.errors import PtyError, PtyPathError, ServeConfigError
from emulator.host.pacing import PacedRunner
from emulator.host.pty import PtyEndpoint
from emulator.hw.uart import BaudGenerator, FrameFormat, UartTransmitter, Wire
from emulator.sim.clock import QuartzClock
from emulator.sim.kernel import Kernel
from emulator.sim.time import PS_PER_S

CHAR_9600_S = 10 / 9600


def poll_until(predicate: Callable[[], bool], timeout_s: float = 5.0, step: Callable[[], object] | None = None) -> None:
    """Call ``step()`` and test ``predicate()`` until it holds (fails after ``timeout_s``)."""
    deadline = time.monotonic() + timeout_s
    while True:
        if step is not None:
            step()
        if predicate():
            return
        if time.monotonic() > deadline:
            raise AssertionError("condition not reached within the timeout")
        time.sleep(0.005)


def read_exactly(fd_read: Callable[[int], bytes], n: int, timeout_s: float = 5.0) -> bytes:
    out = b""
    deadline = time.monotonic() + timeout_s
    while len(out) < n and time.monotonic() < deadline:
        out += fd_read(n - len(out))
    return out


def nonblocking_reader(fd: int) -> Callable[[int], bytes]:
    """read(n) on a non-blocking descriptor: what is there, b"" when nothing is."""

    def read(n: int) -> bytes:
        try:
            return os.read(fd, n)
        except BlockingIOError:
            return b""

    return read


@pytest.fixture
def endpoint(tmp_path: Path):
    warnings: list[str] = []
    ep = PtyEndpoint("gps-out", tmp_path / "gps", 9600, warn=warnings.append)
    ep.open()
    ep.warnings = warnings  # type: ignore[attr-defined]
    yield ep
    ep.close()


# --------------------------------------------------------------------------- creating and removing


def test_open_makes_a_raw_0600_pty_behind_the_symlink_and_close_removes_it(tmp_path: Path) -> None:
    link = tmp_path / "host"
    ep = PtyEndpoint("host", link, 115200)
    ep.open()
    try:
        assert link.is_symlink()
        target = os.readlink(link)
        assert target == ep.slave_path and re.fullmatch(r"/dev/pts/\d+", target)
        assert stat.S_IMODE(os.stat(target).st_mode) == 0o600
        iflag, oflag, cflag, lflag, ispeed, ospeed, _cc = termios.tcgetattr(ep.fileno())
        assert not lflag & (termios.ICANON | termios.ECHO | termios.ISIG)
        assert not oflag & termios.OPOST
        assert not iflag & (termios.ICRNL | termios.IXON)
        assert cflag & termios.CSIZE == termios.CS8 and not cflag & termios.PARENB
        assert ispeed == ospeed == termios.B115200
    finally:
        ep.close()
    assert not link.exists() and not link.is_symlink()
    ep.close()  # idempotent


def test_pty_mode_is_configurable(tmp_path: Path) -> None:
    with PtyEndpoint("host", tmp_path / "host", 115200, mode=0o660) as ep:
        assert stat.S_IMODE(os.stat(ep.slave_path).st_mode) == 0o660


def test_a_stale_symlink_is_replaced(tmp_path: Path) -> None:
    link = tmp_path / "gps"
    link.symlink_to("/dev/pts/does-not-exist")
    with PtyEndpoint("gps-out", link, 9600) as ep:
        assert os.readlink(link) == ep.slave_path


def test_a_file_at_the_path_is_refused_and_left_alone(tmp_path: Path) -> None:
    link = tmp_path / "gps"
    link.write_text("mine")
    ep = PtyEndpoint("gps-out", link, 9600)
    with pytest.raises(PtyPathError, match=r"^--pty gps-out=.*/gps: '.*/gps' exists and is not a symlink; "
                                           r"remove it or choose another path$"):
        ep.open()
    assert link.read_text() == "mine"
    assert ep.master_fd is None


def test_a_missing_folder_is_refused(tmp_path: Path) -> None:
    ep = PtyEndpoint("host", tmp_path / "nope" / "host", 115200)
    with pytest.raises(PtyPathError, match=r"^--pty host=.*/nope/host: folder '.*/nope' does not exist$"):
        ep.open()
    assert isinstance(PtyPathError("x"), OSError)


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"baud": "9600"}, r"^pty x: baud must be an integer, not '9600'$"),
    ({"baud": 0}, r"^pty x: Not a valid baudrate: 0 \(must be > 0\)$"),
    ({"baud": 9600, "mode": 0o1777}, r"^pty x: mode 0o1777 is not a permission mode \(allowed: 0o000..0o777\)$"),
    ({"baud": 9600, "mode": "600"}, r"^pty x: mode must be an integer \(e.g. 0o600\), not '600'$"),
])
def test_bad_settings_are_refused_with_the_value(tmp_path: Path, kwargs: dict, message: str) -> None:
    with pytest.raises(ServeConfigError, match=message):
        PtyEndpoint("x", tmp_path / "x", **kwargs)


def test_writing_to_a_closed_endpoint_is_an_error_only_for_fileno(tmp_path: Path) -> None:
    ep = PtyEndpoint("host", tmp_path / "host", 115200)
    assert ep.write(b"abc") == 0 and ep.read(10) == b""
    with pytest.raises(PtyError, match=r"^pty host: not open$"):
        ep.fileno()


# --------------------------------------------------------------------------- clients


def test_without_a_client_output_is_dropped_and_with_one_it_arrives(endpoint: PtyEndpoint) -> None:
    endpoint.poll()
    assert endpoint.clients == 0
    assert endpoint.write(b"nobody listens") == 0
    assert endpoint.bytes_dropped == len(b"nobody listens")
    with serial.Serial(str(endpoint.link), 9600, timeout=0.05) as port:
        poll_until(lambda: endpoint.clients == 1, step=endpoint.poll)
        assert endpoint.write(b"$GPGGA") == 6
        assert read_exactly(port.read, 6) == b"$GPGGA"
    poll_until(lambda: endpoint.clients == 0, step=endpoint.poll)
    assert endpoint.client_opens == 1


def test_a_reconnecting_client_gets_no_stale_backlog(endpoint: PtyEndpoint) -> None:
    # A bare os.open: pyserial flushes its input on open, which would hide a missing flush.
    flags = os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK
    fd = os.open(endpoint.link, flags)
    poll_until(lambda: endpoint.clients == 1, step=endpoint.poll)
    assert endpoint.write(b"left unread") == len(b"left unread")
    os.close(fd)
    poll_until(lambda: endpoint.clients == 0, step=endpoint.poll)
    assert endpoint.write(b"while away") == 0
    fd = os.open(endpoint.link, flags)
    try:
        poll_until(lambda: endpoint.clients == 1, step=endpoint.poll)
        endpoint.write(b"fresh")

        read = nonblocking_reader(fd)
        assert read_exactly(read, 5) == b"fresh"
        assert read_exactly(read, 1, timeout_s=0.05) == b""  # and nothing after it
    finally:
        os.close(fd)


def test_a_client_that_stops_reading_loses_bytes_but_never_blocks_the_emulator(endpoint: PtyEndpoint) -> None:
    with serial.Serial(str(endpoint.link), 9600, timeout=0.05):
        poll_until(lambda: endpoint.clients == 1, step=endpoint.poll)
        chunk = bytes(range(256)) * 16
        for _ in range(200):  # 800 kB, far beyond any pty buffer
            endpoint.write(chunk)
        assert endpoint.bytes_dropped > 0
        assert endpoint.bytes_written + endpoint.bytes_dropped == 200 * len(chunk)


def test_the_clients_bytes_come_out_of_read(endpoint: PtyEndpoint) -> None:
    with serial.Serial(str(endpoint.link), 9600, timeout=0.05) as port:
        port.write(b"status\n")
        port.flush()
        assert read_exactly(endpoint.read, 7) == b"status\n"
    assert endpoint.bytes_read == 7


def test_a_client_at_another_baud_is_warned_once(endpoint: PtyEndpoint) -> None:
    warnings = endpoint.warnings  # type: ignore[attr-defined]
    with serial.Serial(str(endpoint.link), 9600, timeout=0.05):
        poll_until(lambda: endpoint.clients == 1, step=endpoint.poll)
        endpoint.poll()
    assert warnings == []
    for baud in (115200, 4800):
        with serial.Serial(str(endpoint.link), baud, timeout=0.05):
            poll_until(lambda: endpoint.clients == 1, step=endpoint.poll)
            endpoint.poll()
        poll_until(lambda: endpoint.clients == 0, step=endpoint.poll)
    assert len(warnings) == 1
    assert re.fullmatch(
        r"insfil serve: gps-out: the client set 115200 baud on .*/gps; this endpoint is 9600 baud "
        r"\(a pty passes bytes at any setting; they are paced at 9600 baud\)", warnings[0])


# --------------------------------------------------------------------------- pacing, on a fake clock


class FakeClock:
    """A wall clock that moves only when the loop sleeps (or a test event pushes it)."""

    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now

    def wait(self, _fds: Sequence[int], timeout_s: float) -> None:
        self.now += timeout_s


def uart_9600(kernel: Kernel, wire: Wire) -> UartTransmitter:
    clock = QuartzClock("test", 1_843_200)
    return UartTransmitter(kernel, BaudGenerator(clock, Fraction(1_843_200, 16 * 9600)), FrameFormat(), wire)


def paced(speed: float, clock: FakeClock, **kwargs: Any) -> tuple[Kernel, Wire, UartTransmitter, PacedRunner, list]:
    kernel = Kernel()
    wire = Wire("w")
    tx = uart_9600(kernel, wire)
    runner = PacedRunner(kernel, speed=speed, clock=clock, wait=clock.wait, **kwargs)
    out: list[tuple[float, bytes]] = []
    runner.add_output("w", wire, lambda data: out.append((clock.now, data)))
    return kernel, wire, tx, runner, out


@pytest.mark.parametrize("speed", [1.0, 4.0, 0.5])
def test_each_byte_leaves_when_its_stop_bit_ends_not_in_a_burst(speed: float) -> None:
    clock = FakeClock()
    kernel, wire, tx, runner, out = paced(speed, clock, warn=pytest.fail)
    ends: list[int] = []
    wire.listeners.append(lambda f: ends.append(f.end_ps))
    message = bytes(range(32, 132))
    kernel.schedule(PS_PER_S // 10, tx.write_bytes, message)  # a 100-byte burst queued at once at 0.1 s
    t0 = clock.now
    report = runner.run(PS_PER_S // 2)
    assert b"".join(d for _, d in out) == message
    k = 0
    for t, data in out:
        for _ in data:
            due = t0 + ends[k] / PS_PER_S / speed
            assert due - 1e-9 <= t <= due + 0.001 + 1e-9, (k, t - due)  # never early, at most 1 ms late
            k += 1
    # the burst takes its line time, 100 characters of 10 bits
    assert out[-1][0] - out[0][0] == pytest.approx(99 * CHAR_9600_S / speed, abs=0.0011)
    assert len(out) >= min(100, 0.5 * 100 * CHAR_9600_S / speed / 0.001)  # in many small writes
    assert report.kept_up and report.worst_output_lateness_s <= 0.001 + 1e-9
    assert report.bytes_out == {"w": 100} and report.end_ps == PS_PER_S // 2 and not report.stopped
    assert clock.now - t0 == pytest.approx(0.5 / speed, abs=0.006)


def test_a_kernel_that_falls_behind_is_reported_once_on_the_warning_sink() -> None:
    clock = FakeClock()
    warnings: list[str] = []
    kernel, _wire, tx, runner, out = paced(1.0, clock, warn=warnings.append)

    def heavy() -> None:  # an event that costs 0.5 s of wall time
        clock.now += 0.5
        tx.write_bytes(b"late")

    kernel.schedule(PS_PER_S // 10, heavy)
    kernel.schedule(PS_PER_S * 3 // 10, heavy)
    report = runner.run(PS_PER_S)
    assert not report.kept_up
    assert report.worst_kernel_lag_s == pytest.approx(0.5, abs=0.01)
    assert report.worst_lateness_s >= 0.49
    assert len(warnings) == 1
    assert re.fullmatch(r"insfil serve: the emulator cannot keep up at --speed 1: \d+ ms behind the wall clock "
                        r"at simulated \d+\.\d{3} s \(try a lower --speed\)", warnings[0])
    assert b"".join(d for _, d in out) == b"latelate"


def test_input_is_read_no_faster_than_the_line_carries_it() -> None:
    clock = FakeClock()
    _kernel, _wire, tx, runner, out = paced(1.0, clock, warn=pytest.fail)
    pending = bytearray(b"x" * 300)
    asked: list[int] = []

    def source(n: int) -> bytes:
        asked.append(n)
        data = bytes(pending[:n])
        del pending[:n]
        return data

    runner.add_input("in", source, tx)
    t0 = clock.now
    report = runner.run(PS_PER_S // 2)
    assert b"".join(d for _, d in out) == b"x" * 300
    assert max(asked) <= 3 * runner.lookahead_ps // round(CHAR_9600_S * PS_PER_S) + 2
    assert out[-1][0] - t0 >= 300 * CHAR_9600_S - 1e-6  # not before the line could carry them
    assert report.bytes_in == {"in": 300}


def test_stop_ends_the_run_at_the_kernels_time() -> None:
    clock = FakeClock()
    kernel, _wire, _tx, runner, _out = paced(1.0, clock)
    calls = []
    report = runner.run(10 * PS_PER_S, stop=lambda: calls.append(1) or len(calls) > 20)
    assert report.stopped and report.end_ps == kernel.now
    assert 0 < kernel.now < PS_PER_S


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"speed": 0}, r"^pacing: speed must be a finite number > 0, not 0$"),
    ({"speed": float("inf")}, r"^pacing: speed must be a finite number > 0, not inf$"),
    ({"speed": "2"}, r"^pacing: speed must be a number, not '2'$"),
    ({"step_s": 0.001, "min_sleep_s": 0.002}, r"^pacing: min_sleep_s \(0.002\) must not exceed step_s \(0.001\)$"),
])
def test_bad_pacing_settings_are_refused(kwargs: dict, message: str) -> None:
    with pytest.raises(ServeConfigError, match=message):
        PacedRunner(Kernel(), **kwargs)


def test_two_clients_opening_back_to_back_are_two(endpoint: PtyEndpoint) -> None:
    """inotify merges the second IN_OPEN into the first while unread: counted from the
    events alone they were one client, and the second's close left the first unserved."""
    flags = os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK
    a = os.open(endpoint.link, flags)
    b = os.open(endpoint.link, flags)  # no poll in between
    try:
        poll_until(lambda: endpoint.clients == 2, step=endpoint.poll)
        os.close(b)
        b = -1
        poll_until(lambda: endpoint.clients == 1, step=endpoint.poll)
        assert endpoint.attached and endpoint.write(b"still here") == len(b"still here")

        read = nonblocking_reader(a)
        assert read_exactly(read, 10) == b"still here"
    finally:
        os.close(a)
        if b >= 0:
            os.close(b)


def test_two_clients_closing_back_to_back_leave_none(endpoint: PtyEndpoint) -> None:
    """The closes merged into one event: counted from the events alone one client stayed,
    output went on queueing, and the next client read a backlog."""
    flags = os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK
    a = os.open(endpoint.link, flags)
    poll_until(lambda: endpoint.clients == 1, step=endpoint.poll)
    b = os.open(endpoint.link, flags)
    poll_until(lambda: endpoint.clients == 2, step=endpoint.poll)
    os.close(a)
    os.close(b)
    poll_until(lambda: endpoint.clients == 0, step=endpoint.poll)
    assert endpoint.write(b"nobody") == 0
