"""protocol.nmea: checksum, encoders, strict parser and streaming decoder.

Expected values are derived here from the NMEA 0183 definitions (XOR checksum, ddmm.mmmm
angles, knots = 1852 m/h), never read back from the module under test.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import functools
import math
import operator
import random
import re
from collections import Counter

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from protocol import nmea
from protocol.errors import NmeaError, NmeaTypeError, ProtocolError
from protocol.nmea import (
    GGA, GLL, RMC, VTG, ZDA, NmeaStreamDecoder, Sentence, checksum, combine_date_time,
    encode_gga, encode_gll, encode_gsa, encode_rmc, encode_sentence, encode_vtg, encode_zda, parse_sentence,
)

# The worked example of NMEA 0183 references (e.g. the u-blox and NovAtel manuals).
REFERENCE_BODY = "GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,"
REFERENCE_LINE = b"$" + REFERENCE_BODY.encode() + b"*47\r\n"

TALKERS = ("GP", "GN", "GL", "GA", "GB", "BD", "QZ")
KNOT = 1852.0 / 3600.0


def xor_checksum(text: bytes) -> int:
    """Reference checksum: XOR of every byte, written out independently of the module."""
    value = 0
    for byte in text:
        value ^= byte
    return value


def sentence(body: str, *, lower: bool = False) -> bytes:
    """A correctly checksummed sentence built by the test, not by the module."""
    hex_digits = f"{xor_checksum(body.encode()):02X}"
    return f"${body}*{hex_digits.lower() if lower else hex_digits}\r\n".encode()


def minutes_to_degrees(text: str, hemisphere: str) -> float:
    """ddmm.mmm -> degrees, by string slicing (independent of the module's arithmetic)."""
    point = text.index(".") if "." in text else len(text)
    degrees = int(text[:point - 2])
    minutes = float(text[point - 2:])
    value = degrees + minutes / 60.0
    return -value if hemisphere in "SW" else value


# ---------------------------------------------------------------------------------------
# Checksum and the generic encoder


def test_checksum_of_reference_sentence() -> None:
    assert xor_checksum(REFERENCE_BODY.encode()) == 0x47
    assert checksum(REFERENCE_BODY) == 0x47
    assert checksum(REFERENCE_BODY.encode()) == 0x47


def test_checksum_ignores_dollar_and_tail() -> None:
    assert checksum(REFERENCE_LINE) == 0x47
    assert checksum(bytearray(b"$" + REFERENCE_BODY.encode())) == 0x47
    assert checksum("") == 0


@given(st.binary(max_size=100).filter(lambda b: b"*" not in b and not b.startswith(b"$")))
@settings(max_examples=60)
def test_checksum_is_xor_of_bytes(body: bytes) -> None:
    assert checksum(body) == functools.reduce(operator.xor, body, 0)


def test_checksum_rejects_non_ascii_and_wrong_type() -> None:
    with pytest.raises(NmeaError) as info:
        checksum("GPGGA,é")
    assert info.value.reason == "non-ascii" and info.value.offset == 6
    with pytest.raises(NmeaTypeError, match=r"^checksum body must be bytes or str, got int$"):
        checksum(42)  # type: ignore[arg-type]


def test_encode_sentence_format() -> None:
    line = encode_sentence("GPGGA", REFERENCE_BODY.split(",")[1:])
    assert line == REFERENCE_LINE
    assert re.fullmatch(rb"\$[A-Z0-9]+(,[^,*]*)*\*[0-9A-F]{2}\r\n", line)
    # A checksum with hex letters comes out upper case.
    line = encode_sentence("GPTXT", ["01", "01", "02", "x"])
    expected = f"{xor_checksum(b'GPTXT,01,01,02,x'):02X}"
    assert line.endswith(f"*{expected}\r\n".encode())


def test_encode_sentence_refuses_bad_input() -> None:
    with pytest.raises(NmeaError, match=r"^bad address 'gpgga'") as info:
        encode_sentence("gpgga", [])
    assert info.value.reason == "bad-address"
    with pytest.raises(NmeaError, match=r"^field 1 'a\*b' contains forbidden character '\*'"):
        encode_sentence("GPTXT", ["x", "a*b"])
    with pytest.raises(NmeaError, match=r"^field 0 'a,b' contains forbidden character ','"):
        encode_sentence("GPTXT", ["a,b"])
    with pytest.raises(NmeaTypeError, match=r"^field 0 must be str, got int$"):
        encode_sentence("GPTXT", [1])  # type: ignore[list-item]
    with pytest.raises(NmeaError) as info:
        encode_sentence("GPTXT", ["A" * 80])
    assert info.value.reason == "too-long"
    assert len(encode_sentence("GPTXT", ["A" * 80], max_length=130)) == 1 + 5 + 1 + 80 + 5


def test_error_tree() -> None:
    assert issubclass(NmeaError, ProtocolError) and issubclass(NmeaError, ValueError)
    assert issubclass(NmeaTypeError, ProtocolError) and issubclass(NmeaTypeError, TypeError)


# ---------------------------------------------------------------------------------------
# Typed encoders: round trips through the parser within the printed precision

TIME_TOL = 0.5 * 10 ** -nmea.TIME_DECIMALS + 1e-9
ANGLE_TOL = 0.5 * 10 ** -nmea.LATLON_MINUTE_DECIMALS / 60.0 + 1e-12
KNOTS_TOL = 0.5 * 10 ** -nmea.SPEED_DECIMALS + 1e-9
COURSE_TOL = 0.5 * 10 ** -nmea.COURSE_DECIMALS + 1e-9
ALT_TOL = 0.5 * 10 ** -nmea.ALTITUDE_DECIMALS + 1e-9
HDOP_TOL = 0.5 * 10 ** -nmea.HDOP_DECIMALS + 1e-9

utc_seconds = st.floats(0.0, 86399.99, allow_nan=False)
latitudes = st.floats(-90.0, 90.0, allow_nan=False)
longitudes = st.floats(-180.0, 180.0, allow_nan=False)
speeds = st.floats(0.0, 999.0 * KNOT, allow_nan=False)
courses = st.floats(0.0, 359.99, allow_nan=False)
dates = st.dates(dt.date(1980, 1, 1), dt.date(2079, 12, 31))
talkers = st.sampled_from(TALKERS)


def course_error(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


@given(utc_seconds, latitudes, longitudes, st.integers(0, 8), st.integers(0, 99),
       st.floats(0.0, 99.99), st.floats(-9999.99, 99999.99), st.floats(-999.99, 999.99),
       talkers)
@settings(max_examples=150)
def test_gga_round_trip(t: float, lat: float, lon: float, quality: int, sats: int,
                        hdop: float, alt: float, sep: float, talker: str) -> None:
    line = encode_gga(t, lat, lon, quality=quality, satellites=sats, hdop=hdop,
                      altitude_m=alt, geoid_separation_m=sep, talker=talker)
    assert len(line) <= nmea.STANDARD_MAX_LENGTH
    gga = parse_sentence(line)
    assert isinstance(gga, GGA) and gga.talker == talker
    assert gga.utc_seconds is not None and abs(gga.utc_seconds - t) <= TIME_TOL
    assert gga.lat_deg is not None and abs(gga.lat_deg - lat) <= ANGLE_TOL
    assert gga.lon_deg is not None and abs(gga.lon_deg - lon) <= ANGLE_TOL
    assert (gga.quality, gga.satellites) == (quality, sats)
    assert gga.hdop is not None and abs(gga.hdop - hdop) <= HDOP_TOL
    assert gga.altitude_m is not None and abs(gga.altitude_m - alt) <= ALT_TOL
    assert gga.geoid_separation_m is not None and abs(gga.geoid_separation_m - sep) <= ALT_TOL
    assert (gga.dgps_age_s, gga.dgps_station) == (None, None)


@given(utc_seconds, latitudes, longitudes, speeds, st.none() | courses, dates,
       st.sampled_from("AV"), st.none() | st.sampled_from("ADEN"),
       st.none() | st.floats(-180.0, 180.0), talkers)
@settings(max_examples=150)
def test_rmc_round_trip(t: float, lat: float, lon: float, speed: float, course: float | None,
                        day: dt.date, status: str, mode: str | None, magvar: float | None,
                        talker: str) -> None:
    line = encode_rmc(t, lat, lon, speed, course, day, status=status, mode=mode,
                      magvar_deg=magvar, talker=talker)
    assert len(line) <= nmea.STANDARD_MAX_LENGTH
    rmc = parse_sentence(line)
    assert isinstance(rmc, RMC) and rmc.talker == talker
    assert rmc.utc_seconds is not None and abs(rmc.utc_seconds - t) <= TIME_TOL
    assert rmc.lat_deg is not None and abs(rmc.lat_deg - lat) <= ANGLE_TOL
    assert rmc.lon_deg is not None and abs(rmc.lon_deg - lon) <= ANGLE_TOL
    assert rmc.speed_knots is not None and abs(rmc.speed_knots - speed / KNOT) <= KNOTS_TOL
    assert rmc.speed_mps is not None and abs(rmc.speed_mps - speed) <= KNOTS_TOL * KNOT
    if course is None:
        assert rmc.course_deg is None
    else:
        assert rmc.course_deg is not None and course_error(rmc.course_deg, course) <= COURSE_TOL
    assert rmc.date == day and (rmc.status, rmc.mode, rmc.nav_status) == (status, mode, None)
    if magvar is None:
        assert rmc.magvar_deg is None
    else:
        assert rmc.magvar_deg is not None and abs(rmc.magvar_deg - magvar) <= 0.05 + 1e-9
    assert rmc.valid == (status == "A" and mode != "N")
    stamp = rmc.utc_datetime
    assert stamp is not None and stamp.date() == day
    assert abs((stamp - dt.datetime(day.year, day.month, day.day, tzinfo=dt.timezone.utc))
               .total_seconds() - t) <= TIME_TOL


@given(st.none() | courses, st.none() | speeds, st.none() | courses,
       st.none() | st.sampled_from("ADEN"), talkers)
@settings(max_examples=100)
def test_vtg_round_trip(course: float | None, speed: float | None, magnetic: float | None,
                        mode: str | None, talker: str) -> None:
    line = encode_vtg(course, speed, course_magnetic_deg=magnetic, mode=mode, talker=talker)
    vtg = parse_sentence(line)
    assert isinstance(vtg, VTG) and vtg.talker == talker and vtg.mode == mode
    for parsed, given_course in ((vtg.course_true_deg, course),
                                 (vtg.course_magnetic_deg, magnetic)):
        if given_course is None:
            assert parsed is None
        else:
            assert parsed is not None and course_error(parsed, given_course) <= COURSE_TOL
    if speed is None:
        assert (vtg.speed_knots, vtg.speed_kmh, vtg.speed_mps) == (None, None, None)
    else:
        assert vtg.speed_knots is not None and abs(vtg.speed_knots - speed / KNOT) <= KNOTS_TOL
        assert vtg.speed_kmh is not None and abs(vtg.speed_kmh - speed * 3.6) <= KNOTS_TOL
        assert vtg.speed_mps is not None and abs(vtg.speed_mps - speed) <= KNOTS_TOL * KNOT


@given(utc_seconds, st.dates(dt.date(1, 1, 1), dt.date(9999, 12, 31)),
       st.integers(-13, 13), st.integers(0, 59), talkers)
@settings(max_examples=100)
def test_zda_round_trip(t: float, day: dt.date, tz_h: int, tz_m: int, talker: str) -> None:
    zda = parse_sentence(encode_zda(t, day, tz_hours=tz_h, tz_minutes=tz_m, talker=talker))
    assert isinstance(zda, ZDA) and zda.talker == talker
    assert zda.utc_seconds is not None and abs(zda.utc_seconds - t) <= TIME_TOL
    assert (zda.date, zda.tz_hours, zda.tz_minutes) == (day, tz_h, tz_m)


@given(utc_seconds, st.none() | st.tuples(latitudes, longitudes), st.sampled_from("AV"),
       st.none() | st.sampled_from("ADEN"), talkers)
@settings(max_examples=100)
def test_gll_round_trip(t: float, position: tuple[float, float] | None, status: str, mode: str | None,
                        talker: str) -> None:
    lat, lon = position if position is not None else (None, None)
    gll = parse_sentence(encode_gll(t, lat, lon, status=status, mode=mode, talker=talker))
    assert isinstance(gll, GLL) and gll.talker == talker and (gll.status, gll.mode) == (status, mode)
    assert gll.utc_seconds is not None and abs(gll.utc_seconds - t) <= TIME_TOL
    if position is None:
        assert (gll.lat_deg, gll.lon_deg) == (None, None)
    else:
        assert gll.lat_deg is not None and abs(gll.lat_deg - lat) <= ANGLE_TOL
        assert gll.lon_deg is not None and abs(gll.lon_deg - lon) <= ANGLE_TOL


def test_gsa_carries_the_fix_type_and_hdop_and_leaves_the_rest_empty() -> None:
    assert encode_gsa(3, 0.9) == sentence("GPGSA,A,3,,,,,,,,,,,,,,0.90,")
    assert encode_gsa(1, None, talker="GN") == sentence("GNGSA,A,1,,,,,,,,,,,,,,,")
    gsa = parse_sentence(encode_gsa(2, 12.345, selection="M"))
    assert isinstance(gsa, Sentence) and gsa.sentence_type == "GSA"
    assert gsa.fields[:2] == ("M", "2") and gsa.fields[15] == "12.35" and len(gsa.fields) == 17
    with pytest.raises(nmea.NmeaError):
        encode_gsa(4, 1.0)


def test_encoders_print_documented_precision() -> None:
    line = encode_gga(45296.784, 48.1173, -11.5166667, quality=1, satellites=8, hdop=0.9,
                      altitude_m=545.4, geoid_separation_m=46.9)
    # 48.1173 deg = 48 deg 7.038 min; 11.5166667 deg = 11 deg 31.000002 min.
    assert line == sentence("GPGGA,123456.78,4807.03800,N,01131.00000,W,1,08,0.90,545.40,M,"
                            "46.90,M,,")
    line = encode_rmc(0.0, 0.0, 0.0, 10.0, 359.996, dt.date(2024, 2, 29), magvar_deg=-3.14)
    # 10 m/s = 19.438 kn; 359.996 rounds to 360.00, printed as 0.00.
    assert line == sentence("GPRMC,000000.00,A,0000.00000,N,00000.00000,E,19.438,0.00,290224,"
                            "3.1,W,A")
    assert encode_vtg(None, 1.0, mode=None) == sentence("GPVTG,,T,,M,1.944,N,3.600,K")
    assert encode_zda(3600.5, dt.date(2025, 1, 2)) == sentence("GPZDA,010000.50,02,01,2025,00,00")
    # No position: empty fields, and the angle that rounds to the whole degree carries.
    assert encode_gga(1.0, None, None, quality=0, satellites=0, hdop=None, altitude_m=None,
                      geoid_separation_m=None) == sentence("GPGGA,000001.00,,,,,0,00,,,,,,,")
    assert b",0100.00000,S," in encode_gga(0.0, -(1.0 - 1e-9), 0.0)


def test_encoders_at_their_limits_stay_within_82_characters() -> None:
    gga = encode_gga(86399.994, -90.0, -180.0, quality=8, satellites=99, hdop=99.99,
                     altitude_m=-9999.99, geoid_separation_m=-999.99)
    rmc = encode_rmc(86399.994, -90.0, -180.0, 999.999 * KNOT, 359.99, dt.date(2079, 12, 31),
                     status="V", mode="N", magvar_deg=-180.0)
    assert len(gga) == 82 and len(rmc) == 82


@pytest.mark.parametrize("call, reason, message", [
    (lambda: encode_gga(0.0, 90.5, 0.0), "bad-value", r"^lat_deg must be in \[-90.0, 90.0\], got 90.5$"),
    (lambda: encode_gga(0.0, 0.0, -180.01), "bad-value", r"^lon_deg must be in"),
    (lambda: encode_gga(0.0, 0.0, None), "bad-value", r"^lat_deg and lon_deg must both"),
    (lambda: encode_gga(86399.996, 0.0, 0.0), "bad-value",
     r"^utc_seconds 86399.996 rounds to 24:00:00 at 2 decimals; carry it into the next day's date$"),
    (lambda: encode_gga(86400.0, 0.0, 0.0), "bad-value", r"^utc_seconds must be in \[0.0, 86400.0\)"),
    (lambda: encode_gga(0.0, math.nan, 0.0), "bad-value", r"^lat_deg must be finite, got nan$"),
    (lambda: encode_gga(0.0, 0.0, 0.0, quality=9), "bad-value", r"^quality must be in 0..8, got 9$"),
    (lambda: encode_gga(0.0, 0.0, 0.0, altitude_m=100000.0), "bad-value", r"^altitude_m must print"),
    (lambda: encode_gga(0.0, 0.0, 0.0, talker="PX"), "bad-value", r"^bad talker 'PX'"),
    (lambda: encode_rmc(0.0, 0.0, 0.0, 1.0, 360.0, dt.date(2024, 1, 1)), "bad-value",
     r"^course_deg must be in \[0.0, 360.0\)"),
    (lambda: encode_rmc(0.0, 0.0, 0.0, -1.0, 0.0, dt.date(2024, 1, 1)), "bad-value", r"^speed_mps must"),
    (lambda: encode_rmc(0.0, 0.0, 0.0, 1.0, 0.0, dt.date(2080, 1, 1)), "bad-value",
     r"^date 2080-01-01 cannot be sent with a two-digit year: years 1980..2079 only$"),
    (lambda: encode_rmc(0.0, 0.0, 0.0, 1.0, 0.0, dt.date(2024, 1, 1), mode="X"), "bad-value",
     r"^mode must be one of A, D, E, F, M, N, P, R, S; got 'X'$"),
    (lambda: encode_zda(0.0, dt.date(2024, 1, 1), tz_hours=14), "bad-value", r"^tz_hours must be in"),
])
def test_encoder_value_errors(call: object, reason: str, message: str) -> None:
    with pytest.raises(NmeaError, match=message) as info:
        call()  # type: ignore[operator]
    assert info.value.reason == reason and info.value.offset is None


@pytest.mark.parametrize("call, message", [
    (lambda: encode_gga("0", 0.0, 0.0), r"^utc_seconds must be a real number, got str '0'$"),
    (lambda: encode_gga(0.0, True, 0.0), r"^lat_deg must be a real number, got bool True$"),
    (lambda: encode_gga(0.0, 0.0, 0.0, satellites=8.0), r"^satellites must be an int, got float"),
    (lambda: encode_rmc(0.0, 0.0, 0.0, 1.0, 0.0, "2024-01-01"), r"^date must be a datetime.date"),
    (lambda: encode_vtg(0.0, 0.0, talker=1), r"^talker must be str, got int$"),
])
def test_encoder_type_errors_before_range(call: object, message: str) -> None:
    with pytest.raises(NmeaTypeError, match=message):
        call()  # type: ignore[operator]


def test_encoders_accept_numpy_scalars() -> None:
    np = pytest.importorskip("numpy")
    assert encode_gga(np.float64(1.0), np.float32(1.5), np.float64(2.0),
                      satellites=np.int64(7)) == encode_gga(1.0, 1.5, 2.0, satellites=7)


def test_pynmea2_accepts_our_sentences() -> None:
    pynmea2 = pytest.importorskip("pynmea2", reason="pynmea2 is in the test extra")
    rng = random.Random(20240611)
    for _ in range(200):
        t = rng.uniform(0.0, 86399.99)
        lat, lon = rng.uniform(-90, 90), rng.uniform(-180, 180)
        speed, course = rng.uniform(0, 60), rng.uniform(0, 359.99)
        day = dt.date(2017, 1, 1) + dt.timedelta(days=rng.randrange(20000))
        day = min(day, dt.date(2079, 12, 31))
        lines = [encode_gga(t, lat, lon, talker=rng.choice(TALKERS)),
                 encode_rmc(t, lat, lon, speed, course, day),
                 encode_vtg(course, speed), encode_zda(t, day)]
        for line in lines:
            text = line.decode("ascii")
            assert text.endswith("\r\n")
            parsed = pynmea2.parse(text.strip(), check=True)
            if isinstance(parsed, pynmea2.GGA) or isinstance(parsed, pynmea2.RMC):
                assert abs(parsed.latitude - lat) <= ANGLE_TOL * 1.01
                assert abs(parsed.longitude - lon) <= ANGLE_TOL * 1.01
            if isinstance(parsed, pynmea2.RMC):
                # pynmea2 pivots two-digit years at 69 (strptime), we at 80: compare yy.
                stamp = parsed.datestamp
                assert (stamp.day, stamp.month, stamp.year % 100) == (day.day, day.month, day.year % 100)
                assert abs(float(parsed.spd_over_grnd) - speed / KNOT) <= KNOTS_TOL
    # And pynmea2 really does check: a corrupted checksum is refused.
    bad = encode_gga(1.0, 1.0, 1.0).decode().strip()[:-2] + "00"
    with pytest.raises(pynmea2.ChecksumError):
        pynmea2.parse(bad, check=True)


# ---------------------------------------------------------------------------------------
# Parser


def test_parse_reference_sentence_values() -> None:
    gga = parse_sentence(REFERENCE_LINE)
    assert gga == GGA(talker="GP", utc_text="123519", utc_seconds=12 * 3600 + 35 * 60 + 19,
                      lat_deg=48 + 7.038 / 60, lon_deg=11 + 31.000 / 60, quality=1,
                      satellites=8, hdop=0.9, altitude_m=545.4, geoid_separation_m=46.9,
                      dgps_age_s=None, dgps_station=None)
    assert gga.valid


@pytest.mark.parametrize("talker", TALKERS)
def test_talker_agnostic(talker: str) -> None:
    body = REFERENCE_BODY.replace("GP", talker, 1)
    gga = parse_sentence(sentence(body))
    assert isinstance(gga, GGA) and gga.talker == talker


def test_lower_case_checksum_accepted() -> None:
    body = "GPRMC,205150.00,V,,,,,,,,,,,V"  # magellan-ec10.log: checksum 4a
    assert xor_checksum(body.encode()) == 0x4A
    rmc = parse_sentence(sentence(body, lower=True))
    assert isinstance(rmc, RMC) and rmc.status == "V" and rmc.nav_status == "V"
    assert (rmc.lat_deg, rmc.lon_deg, rmc.speed_mps, rmc.course_deg, rmc.date) == (None,) * 5
    assert not rmc.valid and rmc.utc_datetime is None


def test_bad_checksum_rejected_with_offset() -> None:
    line = REFERENCE_LINE.replace(b"*47", b"*46")
    with pytest.raises(NmeaError, match=r"^bad checksum '46' at offset 63 of .*: computed 47$") as info:
        parse_sentence(line)
    assert info.value.reason == "bad-checksum"
    assert info.value.offset == line.index(b"*") + 1 == 63
    for tail in (b"*4", b"*4G", b"*470", b"*"):
        bad = REFERENCE_LINE.replace(b"*47", tail)
        with pytest.raises(NmeaError) as info:
            parse_sentence(bad)
        assert info.value.reason == "bad-checksum" and info.value.offset == bad.index(b"*")


def test_missing_checksum_policy() -> None:
    line = b"$" + REFERENCE_BODY.encode() + b"\r\n"
    with pytest.raises(NmeaError, match=r"^no checksum \('\*HH'\) at the end of") as info:
        parse_sentence(line)
    assert info.value.reason == "no-checksum" and info.value.offset == len(line) - 2
    assert parse_sentence(line, require_checksum=False) == parse_sentence(REFERENCE_LINE)


def test_length_limits() -> None:
    def txt(total: int) -> bytes:  # a sentence of exactly `total` characters with CR LF
        return sentence("GPTXT," + "A" * (total - len("$GPTXT,*HH\r\n")))

    assert len(txt(82)) == 82 and len(txt(130)) == 130
    assert isinstance(parse_sentence(txt(82), max_length=82), Sentence)
    with pytest.raises(NmeaError, match=r"^line of 83 characters \(counting CR LF\) is longer than 82") as info:
        parse_sentence(txt(83), max_length=82)
    assert info.value.reason == "too-long" and info.value.offset == 80
    assert isinstance(parse_sentence(txt(130)), Sentence)  # default: gpsd's NMEA_MAX
    with pytest.raises(NmeaError) as info:
        parse_sentence(txt(131))
    assert info.value.reason == "too-long" and info.value.offset == 128
    # The limit counts CR LF even for an LF-only or unterminated line.
    with pytest.raises(NmeaError):
        parse_sentence(txt(83)[:-2] + b"\n", max_length=82)
    assert parse_sentence(txt(82)[:-2], max_length=82) == parse_sentence(txt(82))


@pytest.mark.parametrize("position", [1, 10, 40, 62, 64])
def test_nul_rejected_with_offset(position: int) -> None:
    line = REFERENCE_LINE[:position] + b"\x00" + REFERENCE_LINE[position:]
    with pytest.raises(NmeaError, match=rf"^NUL byte at offset {position} of ") as info:
        parse_sentence(line)
    assert info.value.reason == "nul" and info.value.offset == position


@pytest.mark.parametrize("bad_byte", [b"\xb5", b"\x7f", b"\t", b"\x1b"])
def test_non_ascii_rejected(bad_byte: bytes) -> None:
    line = REFERENCE_LINE[:20] + bad_byte + REFERENCE_LINE[20:]
    with pytest.raises(NmeaError) as info:
        parse_sentence(line)
    assert info.value.reason == "non-ascii" and info.value.offset == 20


def test_start_and_terminators() -> None:
    for line in (b"GPGGA,1*00\r\n", b"!AIVDM,1,1,,A,15M67FC000G?ufbE`FepT@3n00Sa,0*5C\r\n", b""):
        with pytest.raises(NmeaError) as info:
            parse_sentence(line)
        assert info.value.reason == "no-dollar" and info.value.offset == 0
    body = REFERENCE_LINE[:-2]
    assert parse_sentence(body + b"\n") == parse_sentence(body) == parse_sentence(REFERENCE_LINE)
    for bad, offset in ((body + b"\r", len(body)), (body + b"\r\nX", len(body)),
                        (body + b"\n\n", len(body))):
        with pytest.raises(NmeaError) as info:
            parse_sentence(bad)
        assert info.value.reason == "bad-terminator" and info.value.offset == offset
    with pytest.raises(NmeaError, match=r"^'\$' at offset 13 starts another sentence") as info:
        parse_sentence(b"$GPGGA,030130$GPGLL,2638.1728,N,08011.3893,W,030131.000,A,A*41\r\n")
    assert info.value.reason == "truncated"


@pytest.mark.parametrize("address", ["GP", "gpGGA", "1PGGA", "GPGGAXXXXXX", "GP-GA", ""])
def test_bad_address(address: str) -> None:
    with pytest.raises(NmeaError) as info:
        parse_sentence(sentence(address + ",1,2"))
    assert info.value.reason == "bad-address" and info.value.offset == 1


def test_generic_and_proprietary_sentences() -> None:
    gsv = parse_sentence(sentence("GLGSV,3,3,11,20,09,138,36,13,,183,51"))
    assert gsv == Sentence(talker="GL", sentence_type="GSV",
                           fields=("3", "3", "11", "20", "09", "138", "36", "13", None, "183", "51"))
    pashr = parse_sentence(sentence("PASHR,204132.000,010.51,T,+00.39,,1,0"))
    assert isinstance(pashr, Sentence) and (pashr.talker, pashr.sentence_type) == ("P", "ASHR")
    # Proprietary sentences are never decoded as typed ones, even if they end in GGA.
    assert isinstance(parse_sentence(sentence("PXGGA,1,2")), Sentence)


@pytest.mark.parametrize("body, index, what", [
    ("GPGGA,126000,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,", 0, "time"),
    ("GPGGA,1235,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,", 0, "time"),
    ("GPGGA,123519,4860.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,", 1, "latitude"),
    ("GPGGA,123519,9100.000,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,", 1, "latitude"),
    ("GPGGA,123519,4807.038,E,01131.000,E,1,08,0.9,545.4,M,46.9,M,,", 2, "hemisphere"),
    ("GPGGA,123519,4807.038,,01131.000,E,1,08,0.9,545.4,M,46.9,M,,", 2, "hemisphere"),
    ("GPGGA,123519,4807.038,N,18100.000,E,1,08,0.9,545.4,M,46.9,M,,", 3, "longitude"),
    ("GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,nan,M,46.9,M,,", 8, "altitude"),
    ("GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,1e3,M,46.9,M,,", 8, "altitude"),
    ("GPGGA,123519,4807.038,N,01131.000,E,x,08,0.9,545.4,M,46.9,M,,", 5, "quality"),
    ("GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,F,46.9,M,,", 9, "unit"),
    ("GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,300223,003.1,W", 8, "date"),
    ("GPRMC,123519,X,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W", 1, "status"),
    ("GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,", 10, "variation"),
    ("GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,,,Q", 11, "mode"),
    ("GPZDA,201530.00,31,02,2019,00,00", 1, "calendar"),
    ("GPZDA,201530.00,04,13,2019,00,00", 2, "month"),
    ("GPZDA,201530.00,04,07,19,00,00", 3, "year"),
    ("GPVTG,054.7,X,034.4,M,005.5,N,010.2,K", 1, "unit"),
])
def test_bad_field_rejected_with_field_offset(body: str, index: int, what: str) -> None:
    line = sentence(body)
    fields = body.split(",")
    expected_offset = 1 + len(",".join(fields[:index + 1])) + 1
    with pytest.raises(NmeaError, match=rf"^bad {fields[0][2:]} .*{what}.* field {index + 1} ") as info:
        parse_sentence(line)
    assert info.value.reason == "bad-field"
    assert info.value.offset == expected_offset
    assert line[expected_offset:].startswith(fields[index + 1].encode())


@pytest.mark.parametrize("body", [
    "GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M",       # 12 fields
    "GPGGA,123519,4807.038,N,01131.000,E,1,08,0.9,545.4,M,46.9,M,,,",    # 15 fields
    "GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1",     # 10 fields
    "GPVTG,054.7,T,034.4,M,005.5,N",                                      # 6 fields
    "GPGLL,4807.038,N,01131.000",                                         # 3 fields
])
def test_wrong_field_count(body: str) -> None:
    with pytest.raises(NmeaError, match=r" fields, expected ") as info:
        parse_sentence(sentence(body))
    assert info.value.reason == "bad-field" and info.value.offset == len(body) + 1


def test_rmc_layouts() -> None:
    base = "GPRMC,123519,A,4807.038,N,01131.000,E,022.4,084.4,230394,003.1,W"
    nmea20 = parse_sentence(sentence(base))
    assert isinstance(nmea20, RMC) and (nmea20.mode, nmea20.nav_status) == (None, None)
    assert nmea20.date == dt.date(1994, 3, 23) and nmea20.magvar_deg == -3.1
    assert nmea20.speed_mps == pytest.approx(22.4 * 1852 / 3600, rel=1e-15)
    v410 = parse_sentence(sentence(base + ",D,S"))
    assert isinstance(v410, RMC) and (v410.mode, v410.nav_status) == ("D", "S") and v410.valid
    not_valid = parse_sentence(sentence(base + ",N"))
    assert isinstance(not_valid, RMC) and not not_valid.valid
    assert parse_sentence(sentence(base.replace("230394", "230379"))).date == dt.date(2079, 3, 23)  # type: ignore[union-attr]


def test_vtg_zda_gll_values() -> None:
    vtg = parse_sentence(sentence("GPVTG,,T,,M,0.048,N,0.089,K,D"))
    assert vtg == VTG(talker="GP", course_true_deg=None, course_magnetic_deg=None,
                      speed_knots=0.048, speed_kmh=0.089, mode="D")
    old = parse_sentence(sentence("GPVTG,054.7,034.4,005.5,010.2"))
    assert old == VTG(talker="GP", course_true_deg=54.7, course_magnetic_deg=34.4,
                      speed_knots=5.5, speed_kmh=10.2, mode=None)
    only_kmh = parse_sentence(sentence("GPVTG,,T,,M,,N,36.0,K,A"))
    assert isinstance(only_kmh, VTG) and only_kmh.speed_mps == pytest.approx(10.0)
    zda = parse_sentence(sentence("GPZDA,005947.00,08,07,2010,+00,00"))
    assert isinstance(zda, ZDA) and zda.date == dt.date(2010, 7, 8) and zda.tz_hours == 0
    assert zda.utc_datetime == dt.datetime(2010, 7, 8, 0, 59, 47, tzinfo=dt.timezone.utc)
    gll = parse_sentence(sentence("GNGLL,4552.65403,S,17030.00668,E,003956.00,A,A"))
    assert gll == GLL(talker="GN", lat_deg=-(45 + 52.65403 / 60), lon_deg=170 + 30.00668 / 60,
                      utc_text="003956.00", utc_seconds=2396.0, status="A", mode="A")
    assert gll.valid


def test_high_precision_angles() -> None:
    # nmea-rtk.log: 8 decimals of a minute; gpsd reports 41.574965910, -93.750571901.
    body = ("GNGGA,132819.60,4134.49795459,N,09345.03431408,W,2,10,0.9,278.161,M,-31.442,M,"
            "6.6,0133")
    gga = parse_sentence(sentence(body))
    assert isinstance(gga, GGA)
    assert gga.lat_deg == pytest.approx(minutes_to_degrees("4134.49795459", "N"), abs=1e-12)
    assert gga.lon_deg == pytest.approx(minutes_to_degrees("09345.03431408", "W"), abs=1e-12)
    assert abs(gga.lat_deg - 41.574965910) < 5e-10 and abs(gga.lon_deg + 93.750571901) < 5e-10
    assert (gga.dgps_age_s, gga.dgps_station) == (6.6, "0133")


def test_combine_date_time_is_exact() -> None:
    day = dt.date(2007, 4, 8)
    utc = dt.timezone.utc
    assert combine_date_time(day, "095255.810") == dt.datetime(2007, 4, 8, 9, 52, 55, 810000, tzinfo=utc)
    assert combine_date_time(day, "095255") == dt.datetime(2007, 4, 8, 9, 52, 55, tzinfo=utc)
    # More than six digits: rounded half to even at the microsecond.
    assert combine_date_time(day, "000000.0000005").microsecond == 0
    assert combine_date_time(day, "000000.0000015").microsecond == 2
    # Leap second: POSIX-style, the first second of the next day.
    assert combine_date_time(day, "235960.50") == dt.datetime(2007, 4, 9, 0, 0, 0, 500000, tzinfo=utc)
    with pytest.raises(NmeaError) as info:
        combine_date_time(day, "25")
    assert info.value.reason == "bad-field"


@given(st.binary(max_size=150))
@settings(max_examples=300)
def test_parse_sentence_raises_only_nmea_errors(line: bytes) -> None:
    try:
        parse_sentence(line)
    except NmeaError as error:
        assert error.reason in nmea.REJECTION_REASONS
        assert error.offset is not None and 0 <= error.offset <= len(line)


def mutated_line(draw: st.DrawFn) -> bytes:
    """A valid sentence with a few random byte edits, to reach every rejection path."""
    base = bytearray(draw(st.sampled_from(VALID_LINES)).rstrip(b"\r\n"))
    for _ in range(draw(st.integers(0, 3))):
        position = draw(st.integers(0, len(base)))
        kind = draw(st.sampled_from(["insert", "replace", "delete"]))
        byte = draw(st.sampled_from([0, 0x0D, 0x24, 0x2A, 0x2C, 0x2E, 0x41, 0x61, 0xB5, 0x30]))
        if kind == "insert":
            base[position:position] = bytes([byte])
        elif kind == "replace" and position < len(base):
            base[position] = byte
        elif position < len(base):
            del base[position]
    return bytes(base).replace(b"\n", b"")


VALID_LINES = [
    REFERENCE_LINE,
    sentence("GNRMC,014500.00,A,4404.1306024,N,12118.8446777,W,0.013,,231221,,,D,V"),
    sentence("GPVTG,0.00,T,,,0.00,N,0.00,K,A"),
    sentence("GPZDA,131519.00,03,02,2016,00,00"),
    sentence("GPGSV,3,3,11,20,09,138,36,13,04,183,51,32,03,113,44,,,,"),
    sentence("GPGLL,2638.1726,N,08011.3892,W,030129.000,A,A"),
]


@given(st.composite(mutated_line)(), st.sampled_from([82, 130]), st.booleans())
@settings(max_examples=300)
def test_decoder_agrees_with_parse_sentence(line: bytes, max_length: int, need_sum: bool) -> None:
    """One line fed to the decoder is judged as parse_sentence judges it, same offset."""
    decoder = NmeaStreamDecoder(max_length=max_length, require_checksum=need_sum,
                                resume_collisions=False)
    records = decoder.feed(line + b"\n")
    decoder.flush()
    try:
        expected = parse_sentence(line + b"\n", max_length=max_length,
                                  require_checksum=need_sum)
    except NmeaError as error:
        if line.startswith(b"$"):
            assert decoder.errors[0].reason == error.reason
            assert decoder.errors[0].offset == error.offset
        assert not records or records[0].offset > 0
    else:
        assert [r.sentence for r in records] == [expected]
        # a mutated line ending in CR is a CR LF sentence once the LF is added: the
        # terminator is not part of raw
        assert records[0].raw == (line[:-1] if line.endswith(b"\r") else line) and records[0].offset == 0


# ---------------------------------------------------------------------------------------
# Streaming decoder


def feed_in_chunks(data: bytes, cuts: list[int], **options: object) -> tuple[list, NmeaStreamDecoder]:
    decoder = NmeaStreamDecoder(**options)  # type: ignore[arg-type]
    records = []
    previous = 0
    for cut in sorted({min(c, len(data)) for c in cuts}) + [len(data)]:
        records += decoder.feed(data[previous:cut])
        previous = cut
    decoder.flush()
    return records, decoder


def summary(records: list, decoder: NmeaStreamDecoder) -> tuple:
    return ([(r.sentence, r.offset, r.raw) for r in records], decoder.accepted,
            dict(decoder.rejected), decoder.collisions_recovered,
            [(e.reason, e.offset) for e in decoder.errors])


TOKENS = ("valid", "lf_valid", "bad_checksum", "nul", "non_ascii", "truncated", "garbage",
          "comment", "too_long", "bad_terminator", "blank")


@st.composite
def stream_plan(draw: st.DrawFn) -> tuple[bytes, list[bytes], Counter[str]]:
    """A stream built from labelled pieces, with what the decoder must make of it."""
    data = bytearray()
    good: list[bytes] = []
    expected: Counter[str] = Counter()
    rng = random.Random(draw(st.integers(0, 2**32 - 1)))
    for token in draw(st.lists(st.sampled_from(TOKENS), max_size=25)):
        line = rng.choice(VALID_LINES)
        body = line[:-2]
        if token == "valid":
            data += line
            good.append(body)
        elif token == "lf_valid":
            data += body + b"\n"
            good.append(body)
        elif token == "bad_checksum":
            wrong = f"{(xor_checksum(body[1:-3]) ^ rng.randrange(1, 256)):02X}".encode()
            data += body[:-2] + wrong + b"\r\n"
            expected["bad-checksum"] += 1
        elif token in ("nul", "non_ascii"):
            position = rng.randrange(1, len(body))
            byte = b"\x00" if token == "nul" else bytes([rng.randrange(0x80, 0x100)])
            data += body[:position] + byte + body[position:] + b"\r\n"
            expected["nul" if token == "nul" else "non-ascii"] += 1
        elif token == "truncated":  # cut off, then a good sentence runs into it
            data += body[:rng.randrange(1, len(body))] + line
            good.append(body)
            expected["truncated"] += 1
        elif token == "garbage":
            junk = bytes(rng.choice(b"abcXYZ019,.*!\x01\x7f\xff\x80 ") for _ in range(rng.randrange(1, 30)))
            data += junk + b"\r\n"
            expected["garbage"] += 1
        elif token == "comment":
            data += b"# Name: test\tlog $GPGGA inside a comment\r\n"
            expected["comment"] += 1
        elif token == "too_long":
            data += sentence("GPTXT," + "A" * rng.randrange(124, 300))
            expected["too-long"] += 1
        elif token == "bad_terminator":
            data += body + b"\r\r\n"
            expected["bad-terminator"] += 1
        else:
            data += b"\r\n"
    return bytes(data), good, expected


@given(stream_plan(), st.lists(st.integers(0, 3000), max_size=40))
@settings(max_examples=200)
def test_stream_counts_every_rejection(plan: tuple, cuts: list[int]) -> None:
    data, good, expected = plan
    records, decoder = feed_in_chunks(data, cuts, resume_collisions=False)
    assert [r.raw for r in records] == good
    assert decoder.accepted == len(good)
    assert decoder.rejected == expected
    for record in records:
        assert data[record.offset:record.offset + len(record.raw)] == record.raw
        assert record.sentence == parse_sentence(record.raw)


@given(st.binary(max_size=3000), st.lists(st.integers(0, 3000), max_size=40))
@settings(max_examples=200)
def test_arbitrary_bytes_never_raise_and_chunking_does_not_matter(data: bytes, cuts: list[int]) -> None:
    one = summary(*feed_in_chunks(data, []))
    many = summary(*feed_in_chunks(data, cuts))
    bytewise = summary(*feed_in_chunks(data, list(range(0, len(data), 7))))
    assert one == many == bytewise
    assert set(one[2]) <= nmea.REJECTION_REASONS


@given(st.lists(st.sampled_from(VALID_LINES + [b"\x00", b"$", b"$GP", b"#c\n", b"xx", b"\r"]),
                max_size=40).map(b"".join),
       st.lists(st.integers(0, 3000), max_size=40))
@settings(max_examples=200)
def test_sentence_soup_chunking_invariance(data: bytes, cuts: list[int]) -> None:
    assert summary(*feed_in_chunks(data, [])) == summary(*feed_in_chunks(data, cuts))


def test_collision_is_resumed_like_gpsd() -> None:
    outer = sentence("GPGSV,4,1,15,02,11,115,36,05,34,060,48,07,00,023,,13,56,090,49")[:-2]
    inner = sentence("PTNTA,20160203131539,2,T4,000000066,+107,3,0,3")
    cut = 27
    data = outer[:cut] + inner + outer[cut:] + b"\r\n" + REFERENCE_LINE
    records, decoder = feed_in_chunks(data, [])
    assert [r.raw for r in records] == [inner[:-2], outer, REFERENCE_LINE[:-2]]
    assert [r.offset for r in records] == [cut, 0, len(data) - len(REFERENCE_LINE)]
    assert decoder.collisions_recovered == 1 and decoder.rejected == Counter()
    # Without resuming, the outer sentence is truncated and its tail is garbage.
    records, decoder = feed_in_chunks(data, [], resume_collisions=False)
    assert [r.raw for r in records] == [inner[:-2], REFERENCE_LINE[:-2]]
    assert decoder.rejected == Counter({"truncated": 1, "garbage": 1})
    assert decoder.errors[0].offset == cut


def test_collision_not_completed_is_truncated() -> None:
    # triton400.log: the cut GGA is followed by a whole sentence, then by another '$'.
    data = (b"$GPGGA,030130$GPGLL,2638.1728,N,08011.3893,W,030131.000,A,A*41\r\n"
            + REFERENCE_LINE)
    records, decoder = feed_in_chunks(data, [])
    assert len(records) == 2 and decoder.rejected == Counter({"truncated": 1})
    assert decoder.errors[0].offset == 13
    assert re.match(r"^sentence b'\$GPGGA,030130' at stream offset 0 was interrupted by '\$' "
                    r"at 13 and not completed$", str(decoder.errors[0]))
    # A reassembled sentence must prove the join with a checksum, even if not required.
    data = b"$GPTXT,ab" + sentence("GPTXT,inner") + b"cd\r\n"
    records, decoder = feed_in_chunks(data, [], require_checksum=False)
    assert [r.raw for r in records] == [sentence("GPTXT,inner")[:-2]]
    assert decoder.rejected == Counter({"truncated": 1})
    # A wrong join fails its checksum.
    outer = sentence("GPTXT,01,01,02,hello")[:-2]
    data = outer[:10] + sentence("GPTXT,inner") + b"X" + outer[10:] + b"\r\n"
    _, decoder = feed_in_chunks(data, [])
    assert decoder.rejected == Counter({"bad-checksum": 1}) and decoder.collisions_recovered == 0


def test_truncated_at_end_of_stream_and_flush() -> None:
    decoder = NmeaStreamDecoder()
    assert decoder.feed(REFERENCE_LINE[:30]) == []
    assert decoder.pending == 30
    decoder.flush()
    assert decoder.rejected == Counter({"truncated": 1}) and decoder.pending == 0
    assert decoder.errors[-1].offset == 30
    assert [r.offset for r in decoder.feed(REFERENCE_LINE)] == [30]


def test_buffer_is_bounded() -> None:
    decoder = NmeaStreamDecoder(max_length=82)
    for _ in range(100):
        decoder.feed(b"$GPTXT," + b"A" * 10_000)
        assert decoder.pending <= 2 * 82
    decoder.feed(b"\r\n" + REFERENCE_LINE)
    assert decoder.accepted == 1 and decoder.rejected["too-long"] == 100
    # Without a '$', garbage is never buffered at all.
    decoder.feed(bytes(range(0x25, 0x7F)) * 1000)
    assert decoder.pending == 0 and decoder.position > 100 * 10_007


def test_decoder_counts_reasons_in_a_fixed_stream() -> None:
    nul = REFERENCE_LINE[:10] + b"\x00" + REFERENCE_LINE[10:]
    bad = REFERENCE_LINE.replace(b"*47", b"*48")
    data = (b"# header\r\n" + b"\xff\xfe junk\r\n" + REFERENCE_LINE + nul + bad
            + REFERENCE_LINE[:-2] + b"\r\rX\n" + b"$GPGGA,1" + REFERENCE_LINE)
    records, decoder = feed_in_chunks(data, [])
    assert decoder.accepted == len(records) == 2
    assert decoder.rejected == Counter({"comment": 1, "garbage": 2, "nul": 1, "bad-checksum": 1,
                                        "bad-terminator": 1, "truncated": 1})
    reasons = [(e.reason, e.offset) for e in decoder.errors]
    start_nul = data.index(nul)
    assert ("nul", start_nul + 10) in reasons
    assert ("bad-checksum", data.index(bad) + bad.index(b"*") + 1) in reasons
    assert ("garbage", 10) in reasons


def test_decoder_argument_checks() -> None:
    with pytest.raises(NmeaTypeError, match=r"^data must be bytes, got str$"):
        NmeaStreamDecoder().feed("$GPGGA")  # type: ignore[arg-type]
    with pytest.raises(NmeaError, match=r"^max_length must be at least 5, got 4$"):
        NmeaStreamDecoder(max_length=4)
    with pytest.raises(NmeaTypeError):
        NmeaStreamDecoder(max_length=82.0)  # type: ignore[arg-type]


def test_records_are_frozen() -> None:
    record = NmeaStreamDecoder().feed(REFERENCE_LINE)[0]
    with pytest.raises(dataclasses.FrozenInstanceError):
        record.offset = 3  # type: ignore[misc]
    with pytest.raises(dataclasses.FrozenInstanceError):
        record.sentence.lat_deg = 0.0  # type: ignore[union-attr]


@pytest.mark.parametrize("body", [
    "GPRMC,100001.00,A,4239.43255,N,02321.32970,E,-5.0,,010624,,,A",  # speed over ground below 0
    "GPGGA,100001.00,4239.43255,N,02321.32970,E,1,08,-1.0,560.00,M,36.50,M,,",  # HDOP below 0
    "GPVTG,45.0,T,,M,-0.5,N,-0.9,K,A",
])
def test_a_negative_speed_or_dilution_is_a_rejected_sentence(body: str) -> None:
    """The NMEA decimal allows a sign, but a speed over ground or an HDOP below 0 is no
    reading a receiver gives: the sentence is refused (the firmware counts it rejected)."""
    line = encode_sentence(body[:5], body[6:].split(","))
    with pytest.raises(NmeaError, match=r"expected a decimal number >= 0"):
        parse_sentence(line)
    unsigned = body.replace("-", "")
    assert type(parse_sentence(encode_sentence(unsigned[:5], unsigned[6:].split(",")))).__name__ == body[2:5]  # unsigned: fine
