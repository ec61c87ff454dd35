"""The serial potentiometer input against real pseudo-terminals fed by a fake board.

The fake board writes ``t_ms,adc\\r\\n`` at 100 Hz into a pty's master side; the input opens a
symlink to the slave side, so a test can "unplug" (close the pty) and "replug" (a new pty
behind the same symlink) the board.
"""

import io
import json
import math
import os
import time
from types import SimpleNamespace

import pytest
from hypothesis import given, strategies as st

from bullet_therapy.devices.inputs import serial as pm
from bullet_therapy.devices.inputs.serial import (Calibration, LineParser, PotentiometerInput, calibrate,
                                                  load_calibration, resolve_port)
from bullet_therapy.devices.inputs.serial import port as pm_port
from bullet_therapy.errors import BadInput

# no real calibration file, no real serial ports (tests/conftest.py)
pytestmark = pytest.mark.usefixtures("config_dir")


def wait_for(predicate, timeout=1.0, step=0.002):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        v = predicate()
        if v:
            return v
        time.sleep(step)
    return predicate()


def wait_value(src, expected, timeout=1.0):
    return wait_for(lambda: abs(src.read(0.0) - expected) < 1e-9, timeout)


# -- the line parser -------------------------------------------------------------------------


def test_parser_drops_and_counts_every_kind_of_bad_line():
    p = LineParser()
    stream = (b"23,5\r\n"                 # tail of a line cut by the port opening: partial
              b"# discomfort_button 1\r\n"
              b"\x00\xff\xfe\r\n"          # garbage, not ASCII
              b"100,51\xe9\r\n"            # non-UTF-8 inside a line
              + b"1" * 200 + b"\r\n"       # overlong
              b"110,1,2\r\n"               # wrong field count
              b"120\r\n"
              b"abc,def\r\n"               # not integers
              b"130,1.5\r\n"
              b"140,\r\n"
              b"150,99999999\r\n"          # adc out of range
              b"160,-1\r\n"
              b"-5,100\r\n"                # t out of range
              b"99999999999,100\r\n"
              b"\r\n\n  \r\n"              # blank lines: ignored, not counted
              b"170,7\r\n"
              b"20,8\r\n"                  # t_ms 150 ms backwards: a stale/corrupt line
              b"180,9\r\n"
              b"181,1023\r\n"
              b"182,0\r\n")
    assert p.feed(stream) == [(170, 7), (180, 9), (181, 1023), (182, 0)]
    assert p.lines_ok == 4
    assert p.dropped == {"partial": 1, "overlong": 1, "not_ascii": 2, "comment": 1, "fields": 2,
                         "not_integer": 3, "adc_range": 2, "t_range": 2, "t_backwards": 1}
    assert len(p._buf) == 0


def test_parser_caps_the_line_buffer():
    p = LineParser(skip_first=False)
    for _ in range(100):                   # 10 kB without a line end
        p.feed(b"7" * 100)
        assert len(p._buf) <= pm.MAX_LINE
    assert p.feed(b"\r\n10,5\r\n") == [(10, 5)]
    assert p.dropped["overlong"] == 1


def test_parser_takes_a_restarted_board_as_a_new_time_base():
    p = LineParser(skip_first=False)
    before = p.feed(b"".join(b"%d,500\r\n" % t for t in range(100000, 100100, 10)))
    after = p.feed(b"".join(b"%d,600\r\n" % t for t in range(0, 200, 10)))   # millis() from 0
    assert len(before) == 10
    assert p.dropped["t_backwards"] == 4 and p.rebased == 1
    assert [r[0] for r in after] == list(range(40, 200, 10))


@given(st.lists(st.binary(max_size=300), max_size=30))
def test_parser_fuzz_random_bytes_never_raise_only_count(chunks):
    p = LineParser()
    readings = []
    for c in chunks:
        readings += p.feed(c)
        assert len(p._buf) <= p.max_line
    assert all(0 <= t <= pm.T_MS_MAX and 0 <= a <= pm.ADC_MAX for t, a in readings)
    assert p.lines_ok == len(readings)
    assert all(n >= 0 for n in p.dropped.values())
    assert set(p.dropped) == set(LineParser.REASONS)


@given(st.binary(max_size=600), st.lists(st.integers(0, 600), max_size=8))
def test_parser_fuzz_any_chunking_gives_the_same_result(data, cuts):
    whole = LineParser()
    expected = whole.feed(data)
    chunked = LineParser()
    got, prev = [], 0
    for c in sorted(cuts) + [len(data)]:
        got += chunked.feed(data[prev:c])
        prev = max(prev, c)
    assert got == expected
    assert chunked.dropped == whole.dropped and chunked.lines_ok == whole.lines_ok


_NO_DIGITS = st.binary(max_size=90).map(
    lambda b: bytes(x for x in b if x not in b"0123456789\r\n"))


@given(st.lists(st.one_of(st.tuples(st.just("ok"), st.integers(0, 1023)),
                          st.tuples(st.just("junk"), _NO_DIGITS)), max_size=40))
def test_parser_fuzz_finds_every_valid_line_among_garbage(lines):
    stream, expected, t = b"\r\n", [], 1000
    for kind, x in lines:
        if kind == "ok":
            t += 10
            stream += b"%d,%d\r\n" % (t, x)
            expected.append((t, x))
        else:
            stream += x + b"\r\n"
    p = LineParser()
    assert p.feed(stream) == expected


# -- calibration and ports (no device) --------------------------------------------------------


def test_calibration_maps_either_direction_and_clips():
    up, down = Calibration(100, 900), Calibration(900, 100)
    assert [up.intensity(a) for a in (0, 100, 500, 900, 1023)] == [0, 0, 0.5, 1, 1]
    assert [down.intensity(a) for a in (1023, 900, 500, 100, 0)] == [0, 0, 0.5, 1, 1]
    with pytest.raises(BadInput):
        Calibration(5, 5)
    with pytest.raises(BadInput):
        Calibration(0, 2000)


def _port(device, vid=None, pid=None, sn=None, desc="n/a"):
    return SimpleNamespace(device=device, vid=vid, pid=pid, serial_number=sn, description=desc)


def test_serial_auto_with_no_board_is_bad_input_saying_how_to_name_the_port():
    for ports in ([], [_port("/dev/ttyS0")]):
        with pytest.raises(BadInput) as e:
            resolve_port("serial:auto", ports=ports)
        msg = str(e.value)
        assert "\n" not in msg and "no potentiometer board found" in msg
        assert "serial:/dev/ttyACM0" in msg
    assert "/dev/ttyS0" in msg


def test_serial_auto_picks_the_one_board_and_refuses_two():
    uno = _port("/dev/ttyACM0", 0x2341, 0x0043, "85739313", "Arduino Uno")
    ch340 = _port("/dev/ttyUSB0", 0x1A86, 0x7523, None, "USB Serial")
    assert resolve_port("serial:auto", ports=[_port("/dev/ttyS0"), uno]) == "/dev/ttyACM0"
    assert resolve_port("serial:auto", ports=[ch340]) == "/dev/ttyUSB0"
    with pytest.raises(BadInput) as e:
        resolve_port("serial:auto", ports=[uno, ch340])
    msg = str(e.value)
    assert "2 boards found" in msg and "/dev/ttyUSB0" in msg and "serial:/dev/ttyACM0" in msg
    assert resolve_port("serial:/dev/ttyACM3") == "/dev/ttyACM3"
    with pytest.raises(BadInput):
        resolve_port("serial:")


def test_board_key_is_the_usb_serial_number_else_the_port():
    uno = _port("/dev/ttyACM0", 0x2341, 0x0043, "85739313")
    assert pm.board_key("/dev/ttyACM0", ports=[uno]) == "sn:85739313"
    assert pm.board_key("/dev/ttyUSB0", ports=[uno]) == "port:/dev/ttyUSB0"


def test_a_port_that_cannot_be_opened_is_one_line_of_bad_input(tmp_path):
    missing = str(tmp_path / "ttyACM9")
    with pytest.raises(BadInput) as e:
        PotentiometerInput(f"serial:{missing}")
    msg = str(e.value)
    assert msg.startswith(f"serial:{missing}: cannot open the port") and "\n" not in msg


def test_an_unusable_calibration_file_is_bad_input_naming_it(config_dir):
    config_dir.mkdir()
    f = config_dir / "calibration.json"
    f.write_text("{not json")
    with pytest.raises(BadInput, match="calibration.json: not a calibration file"):
        load_calibration("port:/dev/ttyACM0")
    f.write_text(json.dumps({"boards": {"port:/dev/ttyACM0": {"rest": 10, "full": 50}}}))
    with pytest.raises(BadInput, match="less than 100 counts apart"):
        load_calibration("port:/dev/ttyACM0")
    pm.save_calibration("port:/dev/ttyACM0", Calibration(10, 1000))   # replaces the bad entry
    assert load_calibration("port:/dev/ttyACM0") == Calibration(10, 1000)
    assert [p.name for p in config_dir.iterdir()] == ["calibration.json"]   # no temp files left


# -- against a pty ----------------------------------------------------------------------------


def test_clean_stream_is_read_through_the_calibration(board):
    board.value = 612
    with PotentiometerInput(f"serial:{board.path}", calibration=(100, 900)) as src:
        assert src.name == f"serial:{board.path}"
        assert wait_value(src, (612 - 100) / 800)
        assert src.healthy and src.poll_events() == []
        board.value = 50                                   # below rest: clipped
        assert wait_value(src, 0.0)
        board.value = 1000                                 # beyond full: clipped
        assert wait_value(src, 1.0)
        time.sleep(0.1)
        c = src.counters
        assert c["lines_ok"] > 10
        assert sum(c["lines_dropped"].values()) - c["lines_dropped"]["partial"] == 0
    with PotentiometerInput(board.path, calibration=Calibration(900, 100)) as src:
        board.value = 700
        assert wait_value(src, 0.25)                       # rest > full works


def test_a_never_calibrated_board_reads_0_to_1023(board):
    with PotentiometerInput(board.path) as src:
        assert src.calibration == Calibration(0, 1023)
        assert src.calibration_source.startswith("default")
        board.value = 1023
        assert wait_value(src, 1.0)


@pytest.mark.slow
def test_the_newest_value_wins_after_a_backlog(board):
    with PotentiometerInput(board.path, calibration=(0, 1000)) as src:
        assert wait_for(lambda: src.healthy)
        board.pause()
        time.sleep(0.02)
        t_ms = int(1000 * (time.monotonic() - board.t0))
        burst = b"".join(b"%d,%d\r\n" % (t_ms, i % 1000) for i in range(500))
        board.write(burst)                                # 500 lines at once ...
        board.write(board.line(777))                      # ... then the new value
        sent = time.monotonic()
        assert wait_value(src, 0.777, timeout=0.5)
        latency = time.monotonic() - sent
        for _ in range(20):                               # and it stays the newest: no queue
            assert src.read(0.0) == pytest.approx(0.777)
            time.sleep(0.002)
        assert src.counters["readings_skipped"] >= 490
        print(f"backlog: 500 lines + 1, newest read {1000 * latency:.1f} ms after it was written")

        # The caller stalls for 0.5 s while the board writes 50 lines: one read catches up.
        board.value = 100
        board.resume()
        time.sleep(0.5)
        board.value = 321
        time.sleep(0.05)
        assert src.read(0.0) == pytest.approx(0.321)


def test_garbage_on_the_line_is_dropped_and_counted_never_a_crash(board):
    with PotentiometerInput(board.path, calibration=(0, 1000)) as src:
        assert wait_for(lambda: src.healthy)
        board.pause()
        board.write(b"\xff\xfe\x00garbage\r\n12,\xe9\xe9\r\n" + b"9" * 5000 + b"\r\n"
                    b"1,2,3\r\nabc,def\r\n13,99999999\r\n-5,100\r\n14,-1\r\n50,5")  # + partial
        board.value = 250
        board.resume()
        assert wait_value(src, 0.25)
        assert src._reader.thread.is_alive() and src.healthy
        d = src.lines_dropped
        for reason in ("not_ascii", "overlong", "fields", "not_integer", "adc_range", "t_range"):
            assert d[reason] >= 1, reason
        assert src.poll_events() == []


def test_a_silent_board_gives_nan_within_200_ms_and_one_fault_then_restored(board):
    with PotentiometerInput(board.path, calibration=(0, 1000)) as src:
        board.value = 400
        assert wait_value(src, 0.4)
        last = board.pause()
        assert wait_for(lambda: math.isnan(src.read(0.0)), timeout=1.0, step=0.001)
        latency = time.monotonic() - last
        assert latency < 0.2
        events = src.poll_events()
        assert [k for k, _ in events] == ["input_fault"]
        assert "no valid reading for" in events[0][1]
        assert not src.healthy
        for _ in range(50):                                 # still faulted: NaN, no more events
            assert math.isnan(src.read(0.0))
            time.sleep(0.004)
        assert src.poll_events() == []
        board.value = 600
        board.resume()
        assert wait_value(src, 0.6)
        events = src.poll_events()
        assert [k for k, _ in events] == ["input_restored"]
        assert src.healthy and src.poll_events() == []
        print(f"silent board: NaN {1000 * latency:.0f} ms after the last line")


@pytest.mark.slow
def test_an_unplugged_port_gives_nan_at_once_and_a_replug_restores(board):
    with PotentiometerInput(board.path, calibration=(0, 1000)) as src:
        board.value = 300
        assert wait_value(src, 0.3)
        gone = board.unplug()
        assert wait_for(lambda: math.isnan(src.read(0.0)), timeout=1.0, step=0.001)
        latency = time.monotonic() - gone
        assert latency < 0.2
        events = src.poll_events()
        assert [k for k, _ in events] == ["input_fault"]
        assert "port error" in events[0][1]
        time.sleep(0.4)                                     # reopening fails meanwhile
        assert math.isnan(src.read(0.0)) and src.poll_events() == []
        assert "cannot reopen" in (src._reader.port_error or "")
        replugged = time.monotonic()
        board.value = 800
        board.replug()
        assert wait_value(src, 0.8, timeout=3.0)
        back = time.monotonic() - replugged
        events = src.poll_events()
        assert [k for k, _ in events] == ["input_restored"]
        assert "port reopened" in events[0][1]
        c = src.counters
        assert c["reconnects"] >= 1 and c["port_errors"] >= 1
        print(f"unplug: NaN {1000 * latency:.1f} ms after the pty closed; "
              f"values again {1000 * back:.0f} ms after the replug")


def test_no_valid_line_at_all_is_bad_input(board):
    board.pause()
    with pytest.raises(BadInput, match="no valid `t_ms,adc` line in 0.3 s"):
        PotentiometerInput(board.path, wait_first_s=0.3)


@pytest.mark.slow
def test_calibration_round_trip_through_the_json_file(board, config_dir):
    board.value = 40
    prompts = []

    def prompt(text):                # the person: rests, then presses when told to
        prompts.append(text)
        board.value = 980 if "PRESS" in text else 40

    out = io.StringIO()
    cal = calibrate(f"serial:{board.path}", prompt=prompt, out=out, collect_s=0.3, settle_s=0.05)
    assert cal == Calibration(40, 980)
    doc = json.loads((config_dir / "calibration.json").read_text())
    entry = doc["boards"][f"port:{board.path}"]
    assert (entry["rest"], entry["full"], entry["port"]) == (40, 980, board.path)
    assert [p[:11] for p in prompts] == ["Step 1 of 2", "Step 2 of 2"]
    assert "rest: 40" in out.getvalue() and "Saved port:" in out.getvalue()
    with PotentiometerInput(f"serial:{board.path}") as src:        # reused: no calibration given
        assert src.calibration == cal and src.calibration_source == "saved"
        board.value = 510
        assert wait_value(src, 0.5)


@pytest.mark.slow
def test_calibration_refuses_rest_and_full_too_close(board, config_dir):
    board.value = 500

    def prompt(text):
        board.value = 560 if "PRESS" in text else 500

    with pytest.raises(BadInput, match="only 60 counts apart") as e:
        calibrate(board.path, prompt=prompt, out=io.StringIO(), collect_s=0.2, settle_s=0.05)
    assert "\n" not in str(e.value)
    assert not (config_dir / "calibration.json").exists()


def test_a_board_back_under_another_name_is_found_by_its_serial_number(board, monkeypatch):
    with PotentiometerInput(board.path, calibration=(0, 1000)) as src:
        board.value = 300
        assert wait_value(src, 0.3)
        src._reader.serial_number = "85739313"    # as list_ports would have said at open
        board.unplug()
        os.unlink(board.path)                      # ttyACM0 is gone ...
        board.path = board.path + "1"              # ... and the board is back as ttyACM1
        monkeypatch.setattr(pm_port, "list_ports", lambda: [_port(board.path, 0x2341, 0x43, "85739313")])
        board.value = 900
        board.replug()
        assert wait_value(src, 0.9, timeout=3.0)
        assert board.path in src.poll_events()[-1][1]
