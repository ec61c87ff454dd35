"""The board's serial port: naming it (``serial:PORT``, ``serial:auto``), knowing which board is
on it (`board_key`), and `PortReader`, the thread that reads it.

pyserial is imported only in this package (`list_ports`, `PortReader`), when a port is used.
"""

from __future__ import annotations

import collections
import errno as _errno
import os
import re
import sys
import threading
import time

from ....errors import BadInput
from .protocol import BAUDRATE, LineParser

#: USB vendor ids of common Arduino-class boards and their USB-serial chips.
BOARD_VIDS = {
    0x2341: "Arduino", 0x2A03: "Arduino.org", 0x1A86: "QinHeng CH340", 0x0403: "FTDI",
    0x10C4: "Silicon Labs CP210x", 0x239A: "Adafruit", 0x1B4F: "SparkFun",
    0x2E8A: "Raspberry Pi", 0x303A: "Espressif", 0x16C0: "Teensy", 0x067B: "Prolific",
}
_BOARD_NAME = re.compile(r"ttyACM|ttyUSB|usbmodem|usbserial|wchusbserial")


def list_ports():
    """The serial ports pyserial sees (``serial.tools.list_ports.comports()``), by device name."""
    from serial.tools import list_ports as _lp
    return sorted(_lp.comports(), key=lambda p: p.device)


def _is_board(port):
    return getattr(port, "vid", None) in BOARD_VIDS or bool(_BOARD_NAME.search(port.device))


def _describe(port):
    desc = getattr(port, "description", None)
    return f"{port.device} ({desc})" if desc and desc != "n/a" and desc != port.device else port.device


def resolve_port(spec, ports=None):
    """``serial:PORT`` -> the port's path; ``serial:auto`` -> the one connected board's port.

    ``ports`` (default `list_ports()`) is what ``serial:auto`` chooses from: ports with the USB
    vendor id of a common Arduino-class board (`BOARD_VIDS`) or named ttyACM*/ttyUSB* (macOS:
    cu.usbmodem*/cu.usbserial*). No board, or more than one, is `BadInput` saying what was found
    and how to name the port. A bare path (no ``serial:``) is taken as the port itself."""
    spec = str(spec)
    port = spec[len("serial:"):] if spec.startswith("serial:") else spec
    if not port.strip():
        raise BadInput(f"{spec!r}: no port named; e.g. serial:/dev/ttyACM0, serial:COM3 or serial:auto")
    if port != "auto":
        return port
    ports = list_ports() if ports is None else list(ports)
    boards = [p for p in ports if _is_board(p)]
    if len(boards) == 1:
        return boards[0].device
    example = "serial:COM3" if sys.platform.startswith("win") else "serial:/dev/ttyACM0"
    if not boards:
        others = ", ".join(_describe(p) for p in ports)
        seen = f"only {others}" if others else "no serial ports at all"
        raise BadInput(f"serial:auto: no potentiometer board found ({seen}); plug the board in, "
                       f"or name its port, e.g. {example}")
    found = ", ".join(_describe(p) for p in boards)
    raise BadInput(f"serial:auto: {len(boards)} boards found ({found}); name one, "
                   f"e.g. serial:{boards[0].device}")


def _port_info(path, ports=None):
    """The list_ports entry of a port path (symlinks such as /dev/serial/by-id/... followed)."""
    try:
        ports = list_ports() if ports is None else ports
    except Exception:            # listing is a convenience: never the reason a trial fails
        return None
    real = os.path.realpath(path)
    for p in ports:
        if p.device == path or os.path.realpath(p.device) == real:
            return p
    return None


def board_key(path, ports=None):
    """The calibration key of the board on ``path``: ``sn:<USB serial number>`` when the board
    has one (so the calibration follows the board from port to port), else ``port:<path>``."""
    info = _port_info(path, ports)
    sn = getattr(info, "serial_number", None) if info is not None else None
    return f"sn:{sn}" if sn else f"port:{path}"


def _why(exc):
    """A short reason from a pyserial / OS exception."""
    code = getattr(exc, "errno", None)
    if isinstance(code, int) and code:
        reason = os.strerror(code)
        if code == _errno.EACCES and sys.platform.startswith("linux"):
            reason += " (add yourself to the dialout group, then log in again)"
        return reason
    text = str(exc).strip() or type(exc).__name__
    return text.splitlines()[0]


class PortReader:
    """The reader thread of one port: bytes -> `LineParser` -> the newest reading, a short
    history and counters; nothing else. Only the newest reading is kept, so a backlog never
    turns into lag; the fault state and the calibration are the caller's (`PotentiometerInput`).

    A port that errors or disappears (unplugged), or stays open but silent for
    ``silent_reopen_s``, is closed and reopened with backoff (``backoff_s``, the last value
    repeated), at the same path or where the board with the same USB ``serial_number`` now is.
    What the thread fills is read under one lock by `snapshot`, `newest_raw`, `recent` and
    `counters`. ``serial_factory(path, baudrate)`` replaces ``serial.Serial`` (tests).
    """

    def __init__(self, path, baudrate=BAUDRATE, *, serial_number=None, silent_reopen_s=3.0,
                 backoff_s=(0.1, 0.2, 0.5, 1.0), serial_factory=None):
        self.path = path
        self.name = f"serial:{path}"
        self.baudrate = int(baudrate)
        self.serial_number = serial_number
        self.silent_reopen_s = float(silent_reopen_s)
        self.backoff_s = tuple(float(b) for b in backoff_s) or (1.0,)
        self._factory = serial_factory
        self._parser = LineParser()
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._first = threading.Event()
        self.thread = None
        # Filled by the reader thread (under the lock):
        self._newest = None              # (arrival monotonic s, t_ms, adc)
        self._seq = 0                    # readings received
        self._recent = collections.deque(maxlen=1024)
        self._connected = True
        self._port_error = None
        self._reconnects = 0
        self._port_errors = 0
        self._current_path = path

    def start(self, wait_first_s=None):
        """Open the port and start the thread (`BadInput` naming the port if it cannot be
        opened); then wait up to ``wait_first_s`` for the first valid reading (`BadInput`, the
        thread stopped, if none arrives; 0 or None: do not wait)."""
        try:
            ser = self._open(self.path)
        except Exception as e:
            raise BadInput(f"{self.name}: cannot open the port ({_why(e)}); check the cable, "
                           f"or name the board's port (serial:auto picks the one connected board)"
                           ) from None
        self.thread = threading.Thread(target=self._run, args=(ser,), name=f"reader {self.name}",
                                       daemon=True)
        self.thread.start()
        if wait_first_s and not self._first.wait(float(wait_first_s)):
            seen = ", ".join(f"{n} {k}" for k, n in self.lines_dropped.items() if n) or "nothing"
            err = self._port_error
            self.close()
            raise BadInput(f"{self.name}: no valid `t_ms,adc` line in {float(wait_first_s):g} s "
                           f"(dropped: {seen}{'; ' + err if err else ''}); is the "
                           f"discomfort_button sketch uploaded, at {self.baudrate} baud?")

    # -- the thread --

    def _open(self, path):
        if self._factory is not None:
            return self._factory(path, self.baudrate)
        import serial
        return serial.Serial(path, self.baudrate, timeout=0.05)

    def _reopen_path(self):
        """The port to reopen: the same path, or where the same board (serial number) is now."""
        if os.path.exists(self.path) or not self.serial_number:
            return self.path
        try:
            for p in list_ports():
                if getattr(p, "serial_number", None) == self.serial_number:
                    return p.device
        except Exception:
            pass
        return self.path

    def _run(self, ser):
        attempt = 0
        last_valid = time.monotonic()
        try:
            while not self._stop.is_set():
                if ser is None:
                    if self._stop.wait(self.backoff_s[min(attempt, len(self.backoff_s) - 1)]):
                        break
                    attempt += 1
                    path = self._reopen_path()
                    try:
                        ser = self._open(path)
                    except Exception as e:
                        with self._lock:
                            self._port_error = f"cannot reopen {path}: {_why(e)}"
                        continue
                    self._parser.restart()
                    last_valid = time.monotonic()
                    with self._lock:
                        self._connected, self._port_error = True, None
                        self._reconnects += 1
                        self._current_path = path
                    continue
                try:
                    data = ser.read(1)
                    if data:
                        waiting = ser.in_waiting
                        if waiting:
                            data += ser.read(waiting)
                except Exception as e:         # unplugged, EIO, a closed handle, ...
                    self._lost(ser, f"port error: {_why(e)}")
                    ser = None
                    continue
                now = time.monotonic()
                readings = self._parser.feed(data) if data else ()
                if readings:
                    t_ms, adc = readings[-1]
                    with self._lock:
                        self._newest = (now, t_ms, adc)
                        self._seq += len(readings)
                        self._recent.extend((now, r[0], r[1]) for r in readings)
                    self._first.set()
                    attempt = 0
                    last_valid = now
                elif now - last_valid > self.silent_reopen_s:
                    # Open but silent: reopen (that also resets an Arduino whose sketch hung).
                    self._lost(ser, f"no valid line for {now - last_valid:.1f} s")
                    ser = None
        except Exception as e:                  # a bug: never a traceback from this thread
            with self._lock:
                self._connected = False
                self._port_error = f"reader stopped: {type(e).__name__}: {e}"
        finally:
            if ser is not None:
                try:
                    ser.close()
                except Exception:
                    pass

    def _lost(self, ser, why):
        try:
            ser.close()
        except Exception:
            pass
        with self._lock:
            self._connected = False
            self._port_error = why
            self._port_errors += 1

    # -- what the caller reads --

    def snapshot(self):
        """``(newest, seq, connected, port_error, reconnects, current_path)``, taken together:
        ``newest`` is ``(arrival monotonic s, t_ms, adc)`` or None, ``seq`` the readings so far."""
        with self._lock:
            return (self._newest, self._seq, self._connected, self._port_error,
                    self._reconnects, self._current_path)

    @property
    def port_error(self):
        """Why the port is not usable now (None while it is)."""
        with self._lock:
            return self._port_error

    def newest_raw(self):
        """The newest reading ``(t_ms, adc)`` as it came (None before the first), fresh or not."""
        with self._lock:
            return None if self._newest is None else self._newest[1:]

    def recent(self, since=None):
        """Readings ``(arrival monotonic s, t_ms, adc)`` of the last ~10 s, arrived after ``since``."""
        with self._lock:
            items = list(self._recent)
        return items if since is None else [r for r in items if r[0] > since]

    @property
    def lines_ok(self):
        return self._parser.lines_ok

    @property
    def lines_dropped(self):
        """Dropped lines by reason (`LineParser.REASONS`)."""
        return dict(self._parser.dropped)

    def counters(self):
        """What the reader saw: lines_ok, lines_dropped (by reason), port_errors, reconnects,
        rebased (board restarts seen in the time stamps), bytes."""
        with self._lock:
            reconnects, errors = self._reconnects, self._port_errors
        return {"lines_ok": self._parser.lines_ok, "lines_dropped": self.lines_dropped,
                "port_errors": errors, "reconnects": reconnects, "rebased": self._parser.rebased,
                "bytes": self._parser.bytes}

    def close(self):
        self._stop.set()
        if self.thread is not None and self.thread is not threading.current_thread():
            self.thread.join(2.0)
