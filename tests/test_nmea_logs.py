"""Real receivers' NMEA logs (GPSD project regression logs) against gpsd's own output.

``tests/data/nmea/NAME.log`` is what a receiver sent; ``NAME.log.chk`` is what gpsd made
of it: every NMEA sentence its packet layer accepted, echoed as a ``$`` line, each
followed by the JSON reports (TPV = time, position, velocity) that sentence triggered.
See ``tests/data/nmea/README.md`` for what each log shows.

Two comparisons, each able to fail (``test_comparison_catches_*``):

1. Sentences. The sentences our decoder accepts, in order, must be exactly gpsd's ``$``
   lines: this checks both what we accept and what we reject (the Firefly's bad GGA
   checksums, the Triton's cut-off GGA, the iSync's collision that gpsd reassembles).
2. Fixes. gpsd merges the sentences of one epoch (one time of day) into its TPV reports,
   so each TPV is compared with what our parsed sentences say about the TPV's epoch *up
   to the sentence that triggered it*:

   * ``lat``/``lon``: the position of the last GGA (quality > 0), RMC or GLL (status A)
     of that epoch (or, for a TPV without time, the last such position), within 1e-6
     degree; a TPV position with no such sentence is a mismatch.
   * ``speed``: the RMC or VTG speed of that epoch, within 0.0005 m/s (gpsd prints three
     decimals). When the epoch has had no speed sentence yet, gpsd derives speed from
     successive positions (10 Hz GGA in ``rst39``, GGA before RMC in ``haicom-305N``);
     that is not a parse result, so those speeds are counted as derived and not compared.
   * ``track``: the RMC/VTG course of the epoch, within 5e-5 degree (four decimals); a
     TPV track without a course, or a course the TPV omits, is a mismatch.
   * ``time``: our date (RMC/ZDA) and the epoch's time field must give the TPV time to the
     millisecond; gpsd moved the 2014 date of ``rst39.log`` forward by 1024 GPS weeks
     (its week-rollover heuristic, HARDWARE.md), which is applied for that log only.
   * ``mode``: a TPV triggered by a GGA/RMC/GLL has a fix (mode >= 2) exactly when our
     parse of that sentence is valid.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import functools
import json
import operator
import random
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from protocol.nmea import (
    GGA, GLL, RMC, VTG, ZDA, NmeaRecord, NmeaStreamDecoder, NmeaMessage, combine_date_time,
)

LOG_DIR = Path(__file__).resolve().parent / "data" / "nmea"
ALL_LOGS = sorted(path.name for path in LOG_DIR.glob("*.log"))
CHECKED_LOGS = [name for name in ALL_LOGS if (LOG_DIR / f"{name}.chk").exists()]

# gpsd's GPS week-rollover heuristic moved this log's two-digit-year date (2014-02-19)
# forward by 1024 weeks; the parser reports what the receiver sent.
ROLLOVER_WEEKS = {"rst39.log": 1024}
# Damage described in the README, as the decoder must count it.
TRUNCATED = {"triton400.log": 1}
COLLISIONS = {"isync.log": 1}

POSITION_TOL_DEG = 1e-6
SPEED_TOL_MPS = 0.0005 + 1e-9
TRACK_TOL_DEG = 0.00005 + 1e-9


def read_log(name: str) -> bytes:
    return (LOG_DIR / name).read_bytes()


@dataclass(frozen=True)
class GpsdOutput:
    sentences: list[bytes]
    tpvs: list[tuple[int, dict]]  # (index of the sentence after which it came, report)


@functools.lru_cache(maxsize=None)
def gpsd_output(name: str) -> GpsdOutput:
    sentences: list[bytes] = []
    tpvs: list[tuple[int, dict]] = []
    for line in (LOG_DIR / f"{name}.chk").read_bytes().splitlines():
        if line.startswith(b"$"):
            sentences.append(line)
        elif line.startswith(b"{"):
            report = json.loads(line)
            if report["class"] == "TPV":
                tpvs.append((len(sentences) - 1, report))
    return GpsdOutput(sentences, tpvs)


def decode(data: bytes, cuts: Sequence[int] = (),
           **options: object) -> tuple[list[NmeaRecord], NmeaStreamDecoder]:
    decoder = NmeaStreamDecoder(**options)  # type: ignore[arg-type]
    records: list[NmeaRecord] = []
    previous = 0
    for cut in [*sorted(set(cuts)), len(data)]:
        records += decoder.feed(data[previous:cut])
        previous = cut
    decoder.flush()
    return records, decoder


@functools.lru_cache(maxsize=None)
def decoded(name: str) -> tuple[tuple[NmeaRecord, ...], NmeaStreamDecoder]:
    records, decoder = decode(read_log(name))
    return tuple(records), decoder


def epoch_ms(seconds_of_day: float) -> int:
    return round(seconds_of_day * 1000)


def tpv_time(report: dict) -> dt.datetime:
    return dt.datetime.fromisoformat(report["time"].replace("Z", "+00:00"))


@dataclass
class Comparison:
    positions: int = 0
    speeds: int = 0
    derived_speeds: int = 0
    tracks: int = 0
    times: int = 0
    modes: int = 0
    mismatches: list[str] = field(default_factory=list)


def compare_with_gpsd(name: str, sentences: Sequence[NmeaMessage]) -> Comparison:
    """Compare our parsed sentences (in stream order) with gpsd's TPV reports."""
    output = gpsd_output(name)
    result = Comparison()
    if len(sentences) != len(output.sentences):
        result.mismatches.append(f"{len(sentences)} sentences, gpsd has {len(output.sentences)}")
        return result
    shift = dt.timedelta(weeks=ROLLOVER_WEEKS.get(name, 0))
    by_trigger: dict[int, list[dict]] = {}
    for index, report in output.tpvs:
        by_trigger.setdefault(index, []).append(report)
    positions: dict[int, tuple[float, float]] = {}
    speeds: dict[int, float] = {}
    tracks: dict[int, float | None] = {}
    utc_texts: dict[int, str] = {}
    last_position: tuple[float, float] | None = None
    epoch: int | None = None
    date: dt.date | None = None
    for index, sentence in enumerate(sentences):
        if isinstance(sentence, (GGA, RMC, GLL)) and sentence.utc_seconds is not None:
            epoch = epoch_ms(sentence.utc_seconds)
            assert sentence.utc_text is not None
            utc_texts[epoch] = sentence.utc_text
        if _reports_position(sentence):
            assert sentence.lat_deg is not None and sentence.lon_deg is not None
            last_position = positions[epoch if epoch is not None else -1] = (
                sentence.lat_deg, sentence.lon_deg)
        if isinstance(sentence, RMC) and sentence.valid and epoch is not None:
            if sentence.speed_mps is not None:
                speeds[epoch] = sentence.speed_mps
            tracks[epoch] = sentence.course_deg
        if isinstance(sentence, VTG) and epoch is not None:
            if sentence.speed_mps is not None:
                speeds[epoch] = sentence.speed_mps
            tracks[epoch] = sentence.course_true_deg
        if isinstance(sentence, (RMC, ZDA)) and sentence.date is not None:
            date = sentence.date
        for report in by_trigger.get(index, []):
            where = f"{name}: TPV after sentence {index} {output.sentences[index][:30]!r}"
            at = epoch_ms(_seconds_of_day(tpv_time(report))) if "time" in report else None
            if "lat" in report:
                expected = positions.get(at) if at is not None else last_position
                if expected is None:
                    result.mismatches.append(f"{where}: gpsd has a position, we have none")
                else:
                    result.positions += 1
                    if (abs(expected[0] - report["lat"]) > POSITION_TOL_DEG
                            or abs(expected[1] - report["lon"]) > POSITION_TOL_DEG):
                        result.mismatches.append(
                            f"{where}: position {expected} vs gpsd {report['lat']}, {report['lon']}")
            if "speed" in report:
                if at is None or at not in speeds:
                    result.derived_speeds += 1
                else:
                    result.speeds += 1
                    if abs(speeds[at] - report["speed"]) > SPEED_TOL_MPS:
                        result.mismatches.append(f"{where}: speed {speeds[at]} vs {report['speed']}")
            course = tracks.get(at) if at is not None else None
            if "track" in report:
                if course is None:
                    result.mismatches.append(f"{where}: gpsd has track, we have no course")
                else:
                    result.tracks += 1
                    if abs(course - report["track"]) > TRACK_TOL_DEG:
                        result.mismatches.append(f"{where}: track {course} vs {report['track']}")
            elif course is not None:
                result.mismatches.append(f"{where}: we have course {course}, gpsd has no track")
            if at is not None and date is not None and at in utc_texts:
                result.times += 1
                ours = combine_date_time(date, utc_texts[at]) + shift
                if ours != tpv_time(report):
                    result.mismatches.append(f"{where}: time {ours} vs {report['time']}")
            if isinstance(sentence, (GGA, RMC, GLL)):
                result.modes += 1
                if (report["mode"] >= 2) != sentence.valid:
                    result.mismatches.append(
                        f"{where}: mode {report['mode']} vs valid={sentence.valid}")
    return result


def _reports_position(sentence: NmeaMessage) -> bool:
    """A position gpsd takes: RMC/GLL status A, or GGA with quality > 0.

    Not quite ``GGA.valid``: a SiRF-II's quality-1 GGA with 00 satellites is no fix by
    itself (gpsd reports mode 1 after it, as ``valid`` is False), but gpsd still keeps its
    position and reports it when the following GSA says 2D fix (haicom-305N.log).
    """
    if isinstance(sentence, GGA):
        return bool(sentence.quality) and sentence.lat_deg is not None
    return isinstance(sentence, (RMC, GLL)) and sentence.valid


def _seconds_of_day(stamp: dt.datetime) -> float:
    return stamp.hour * 3600 + stamp.minute * 60 + stamp.second + stamp.microsecond / 1e6


# ---------------------------------------------------------------------------------------


def test_log_inventory() -> None:
    # Every log is covered: those with gpsd output by the parametrized tests, the one
    # without (gpsd's regression suite has no .chk for it) by its own test below.
    assert len(CHECKED_LOGS) == 9
    assert sorted(set(ALL_LOGS) - set(CHECKED_LOGS)) == ["hp58534a.log"]
    for name in ("COPYING", "README.md"):
        assert (LOG_DIR / name).is_file()


@pytest.mark.parametrize("name", CHECKED_LOGS)
def test_accepted_sentences_are_gpsds(name: str) -> None:
    records, decoder = decoded(name)
    assert [record.raw for record in records] == gpsd_output(name).sentences
    assert decoder.accepted == len(records)


@pytest.mark.parametrize("name", CHECKED_LOGS)
def test_fixes_match_gpsd(name: str) -> None:
    records, _ = decoded(name)
    result = compare_with_gpsd(name, [record.sentence for record in records])
    assert result.mismatches == []
    tpvs = [report for _, report in gpsd_output(name).tpvs]
    # Everything gpsd reported was compared, except the speeds it derived itself.
    assert result.positions == sum("lat" in report for report in tpvs) > 0
    assert result.tracks == sum("track" in report for report in tpvs)
    assert result.speeds + result.derived_speeds == sum("speed" in report for report in tpvs)
    assert result.speeds > 0
    assert result.times > 0 and result.modes > 0


def test_fix_comparison_totals() -> None:
    """The measured coverage of the comparison, pinned so that it cannot shrink silently."""
    totals = Counter()
    for name in CHECKED_LOGS:
        records, _ = decoded(name)
        result = compare_with_gpsd(name, [record.sentence for record in records])
        totals.update(positions=result.positions, speeds=result.speeds, tracks=result.tracks,
                      derived=result.derived_speeds, times=result.times, modes=result.modes)
    assert totals == Counter(positions=578, speeds=410, derived=163, tracks=310, times=573,
                             modes=379)


def _negate_latitude(sentence: NmeaMessage) -> NmeaMessage:
    if isinstance(sentence, (GGA, RMC, GLL)) and sentence.lat_deg is not None:
        return dataclasses.replace(sentence, lat_deg=-sentence.lat_deg)
    return sentence


def _minutes_as_decimal_degrees(sentence: NmeaMessage) -> NmeaMessage:
    # The classic bug: ddmm.mmmm read as dd.mmmmmm (4807.038 -> 48.07038).
    if isinstance(sentence, (GGA, RMC, GLL)) and sentence.lon_deg is not None:
        degrees = int(abs(sentence.lon_deg))
        minutes = (abs(sentence.lon_deg) - degrees) * 60
        wrong = degrees + minutes / 100
        return dataclasses.replace(sentence, lon_deg=wrong if sentence.lon_deg > 0 else -wrong)
    return sentence


def _knots_as_mps(sentence: NmeaMessage) -> NmeaMessage:
    if isinstance(sentence, RMC) and sentence.speed_knots is not None:
        return dataclasses.replace(sentence, speed_mps=sentence.speed_knots)
    if isinstance(sentence, VTG) and sentence.speed_knots is not None:
        return dataclasses.replace(sentence, speed_kmh=None,
                                   speed_knots=sentence.speed_knots / (1852 / 3600))
    return sentence


@pytest.mark.parametrize("name", CHECKED_LOGS)
@pytest.mark.parametrize("breakage", [_negate_latitude, _minutes_as_decimal_degrees])
def test_comparison_catches_wrong_position_parse(
        name: str, breakage: Callable[[NmeaMessage], NmeaMessage]) -> None:
    records, _ = decoded(name)
    result = compare_with_gpsd(name, [breakage(record.sentence) for record in records])
    assert len(result.mismatches) > 0


def test_comparison_catches_wrong_speed_units() -> None:
    caught = []
    for name in CHECKED_LOGS:
        records, _ = decoded(name)
        if compare_with_gpsd(name, [_knots_as_mps(r.sentence) for r in records]).mismatches:
            caught.append(name)
    # Firefly-II, Magellan EC-10 and Triton 400 send speed 0.0 in every RMC (the Triton's
    # nonzero TPV speeds are gpsd's own, from positions): the units cannot show there.
    assert sorted(set(CHECKED_LOGS) - set(caught)) == [
        "firefly-II.log", "magellan-ec10.log", "triton400.log"]


def test_comparison_catches_accepting_what_gpsd_rejects() -> None:
    """A splitter that takes every '$' line as it comes (no checksum, no collision
    handling) disagrees with gpsd on exactly the damaged logs."""
    disagree = []
    for name in CHECKED_LOGS:
        naive = [line.rstrip(b"\r") for line in read_log(name).splitlines()
                 if line.startswith(b"$")]
        if naive != gpsd_output(name).sentences:
            disagree.append(name)
    assert disagree == ["firefly-II.log", "isync.log", "triton400.log"]


@pytest.mark.parametrize("name", CHECKED_LOGS)
def test_rejections_are_counted(name: str) -> None:
    data = read_log(name)
    lines = data.splitlines()
    comments = sum(line.startswith(b"#") for line in lines)

    def checksum_is_wrong(line: bytes) -> bool:
        body, _, given = line.rstrip(b"\r")[1:].partition(b"*")
        return int(given, 16) != functools.reduce(operator.xor, body, 0)

    bad_checksums = sum(checksum_is_wrong(line) for line in lines
                        if line.startswith(b"$") and line.count(b"$") == 1 and b"*" in line)
    _, decoder = decoded(name)
    expected = Counter({"comment": comments, "bad-checksum": bad_checksums,
                        "truncated": TRUNCATED.get(name, 0)})
    assert decoder.rejected == +expected
    assert decoder.collisions_recovered == COLLISIONS.get(name, 0)
    if name == "firefly-II.log":  # README: every GGA has a wrong checksum
        assert bad_checksums == sum(b"GPGGA" in line for line in lines) == 23


@pytest.mark.parametrize("name", ALL_LOGS)
def test_any_chunking_gives_the_same_result(name: str) -> None:
    data = read_log(name)
    rng = random.Random(f"nmea-chunks-{name}")
    cuts = sorted(rng.sample(range(1, len(data)), k=min(400, len(data) - 1)))
    one_records, one = decode(data)
    many_records, many = decode(data, cuts)
    assert many_records == one_records
    assert (many.accepted, many.rejected, many.collisions_recovered) == (
        one.accepted, one.rejected, one.collisions_recovered)
    assert [(e.reason, e.offset) for e in many.errors] == [(e.reason, e.offset) for e in one.errors]


@pytest.mark.parametrize("name", ["nmea-rtk.log", "ublox-f9p-hpnmea.log"])
def test_standard_length_limit_rejects_high_precision_lines(name: str) -> None:
    # With the standard's 82 characters instead of gpsd's limit, exactly the lines longer
    # than 82 (counting CR LF) are rejected; they are real receivers' output, hence the
    # default.
    lines = [line.rstrip(b"\r") for line in read_log(name).splitlines() if line.startswith(b"$")]
    too_long = sum(len(line) + 2 > 82 for line in lines)
    records, decoder = decode(read_log(name), max_length=82)
    assert too_long > 0
    assert decoder.rejected["too-long"] == too_long
    assert decoder.accepted == len(gpsd_output(name).sentences) - too_long == len(records)
    assert all(len(record.raw) + 2 <= 82 for record in records)


def test_checksumless_log() -> None:
    """hp58534a.log sends no checksums at all ("everything ignored" by gpsd 2.95)."""
    data = read_log("hp58534a.log")
    dollar_lines = [line for line in data.splitlines() if line.startswith(b"$")]
    assert all(b"*" not in line for line in dollar_lines)
    records, decoder = decode(data)
    assert records == [] and decoder.rejected["no-checksum"] == len(dollar_lines) == 13
    records, decoder = decode(data, require_checksum=False)
    assert decoder.accepted == 13 and decoder.rejected == Counter({"comment": 8})
    gga = records[0].sentence
    assert isinstance(gga, GGA)
    # $GPGGA,222449,3349.0337,S,01843.9282,E,1,07,02.31,000115.4,M,0033.3,M,,
    assert gga.utc_seconds == 22 * 3600 + 24 * 60 + 49
    assert gga.lat_deg == pytest.approx(-(33 + 49.0337 / 60), abs=1e-12)
    assert gga.lon_deg == pytest.approx(18 + 43.9282 / 60, abs=1e-12)
    assert (gga.quality, gga.satellites, gga.hdop, gga.altitude_m) == (1, 7, 2.31, 115.4)
    zda = records[1].sentence
    assert isinstance(zda, ZDA) and zda.utc_datetime == dt.datetime(
        2010, 10, 25, 22, 24, 49, tzinfo=dt.timezone.utc)
    vtg = records[5].sentence
    assert isinstance(vtg, VTG) and vtg.speed_knots == 0.0 and vtg.speed_kmh == 0.1
