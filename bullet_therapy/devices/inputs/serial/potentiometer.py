"""`PotentiometerInput`: the paper's handheld button on its board, as an input source.

A `port.PortReader` thread only turns bytes into readings and keeps the NEWEST one; ``read(t)``
on the caller's thread maps it through the board's `calibration.Calibration` (rest -> 0, full
press -> 1, linear, clipped), so a backlog never turns into lag.

Faults: when no valid reading has arrived for ``fault_after_s`` (0.15 s, so that ``read``
returns NaN at most 200 ms after the last reading) or the port errors or disappears (unplugged),
``read`` returns NaN, ``healthy`` is False and `poll_events` yields ``("input_fault", why)``
once; the reader reopens the port with backoff (0.1, 0.2, 0.5, 1 s, 1 s, ...), and once valid
readings flow again `poll_events` yields ``("input_restored", detail)``.
"""

from __future__ import annotations

import math
import threading
import time

from ..base import InputSource
from .calibration import DEFAULT_CALIBRATION, Calibration, load_calibration
from .port import PortReader, _port_info, resolve_port
from .protocol import BAUDRATE


class PotentiometerInput(InputSource):
    """The potentiometer board on a serial port, as an input source named ``serial:PORT``.

    ``port``: ``serial:PORT``, ``serial:auto`` or a bare port path. ``calibration``: a
    `Calibration`, a ``(rest, full)`` pair, or None for the board's saved calibration (rest 0,
    full 1023 when it was never calibrated). The port is opened here (`BadInput` naming the
    port if it cannot be), and the constructor waits up to ``wait_first_s`` for the first valid
    reading (the board resets when the port opens; `BadInput` if nothing valid arrives; 0 or
    None: do not wait). Until the first reading ``read`` is NaN without a fault; if none has
    come ``startup_s`` after opening, that is a fault.

    Counters (`counters`, `lines_ok`, `lines_dropped`) say what the reader saw; ``recent``
    readings (about 10 s) serve calibration.
    """

    def __init__(self, port, calibration=None, *, baudrate=BAUDRATE, fault_after_s=0.15,
                 wait_first_s=3.0, startup_s=3.0, silent_reopen_s=3.0,
                 backoff_s=(0.1, 0.2, 0.5, 1.0), restore_after=3, config_path=None,
                 serial_factory=None):
        self.path = resolve_port(port)
        self.name = f"serial:{self.path}"
        self.baudrate = int(baudrate)
        self.fault_after_s = float(fault_after_s)
        self.startup_s = float(startup_s)
        self.restore_after = max(1, int(restore_after))
        info = _port_info(self.path)
        serial_number = getattr(info, "serial_number", None) if info is not None else None
        self.description = getattr(info, "description", None) if info is not None else None
        self.key = f"sn:{serial_number}" if serial_number else f"port:{self.path}"
        if calibration is None:
            saved = load_calibration(self.key, config_path)
            self.calibration = saved or DEFAULT_CALIBRATION
            self.calibration_source = ("saved" if saved else "default (never calibrated)")
        elif isinstance(calibration, Calibration):
            self.calibration, self.calibration_source = calibration, "given"
        else:
            rest, full = calibration
            self.calibration, self.calibration_source = Calibration(rest, full), "given"

        self._reader = PortReader(self.path, self.baudrate, serial_number=serial_number,
                                  silent_reopen_s=silent_reopen_s, backoff_s=backoff_s,
                                  serial_factory=serial_factory)
        self._caller_lock = threading.RLock()    # the fault state (read, healthy, poll_events)
        self._opened_at = time.monotonic()
        self._faulted = False
        self._fault_since = None
        self._fault_seq = 0
        self._fault_reconnects = 0
        self._ever = False
        self._events = []
        self._last_read_seq = 0
        self._skipped = 0
        self._reader.start(wait_first_s)

    @property
    def serial_number(self):
        """The board's USB serial number (None if it has none): how the reader finds it again."""
        return self._reader.serial_number

    # -- the caller's side: the fault state and the intensity --

    def _check(self, now):
        """Update the fault state; return (usable, newest reading, readings so far)."""
        with self._caller_lock:
            return self._check_locked(now)

    def _check_locked(self, now):
        newest, seq, connected, err, reconnects, path = self._reader.snapshot()
        fresh = newest is not None and now - newest[0] <= self.fault_after_s
        ok = fresh and connected
        if not self._faulted:
            if ok:
                self._ever = True
                return True, newest, seq
            if not self._ever and now - self._opened_at < self.startup_s and connected:
                return False, newest, seq             # still starting up: not a fault yet
            if not connected:
                why = err or "port lost"
            elif newest is None:
                why = f"no valid reading since the port opened {now - self._opened_at:.1f} s ago"
            else:
                why = f"no valid reading for {1000 * (now - newest[0]):.0f} ms"
            self._faulted, self._fault_since = True, now
            self._fault_seq, self._fault_reconnects = seq, reconnects
            self._events.append(("input_fault", f"{self.name}: {why}"))
            return False, newest, seq
        if ok and seq - self._fault_seq >= self.restore_after:
            self._faulted, self._ever = False, True
            detail = f"{self.name}: readings again after {now - self._fault_since:.2f} s"
            if reconnects > self._fault_reconnects:
                detail += f" (port reopened: {path})"
            self._events.append(("input_restored", detail))
            return True, newest, seq
        return False, newest, seq

    def read(self, t=None):
        """The intensity now, in [0, 1], from the newest reading; NaN while faulted."""
        with self._caller_lock:
            ok, newest, seq = self._check(time.monotonic())
            if not ok:
                return math.nan
            if seq > self._last_read_seq + 1:
                self._skipped += seq - self._last_read_seq - 1
            self._last_read_seq = seq
            return self.calibration.intensity(newest[2])

    @property
    def healthy(self):
        return self._check(time.monotonic())[0]

    def poll_events(self):
        with self._caller_lock:
            self._check(time.monotonic())
            events, self._events = self._events, []
            return events

    def newest_raw(self):
        """The newest reading ``(t_ms, adc)`` as it came (None before the first), fresh or not."""
        return self._reader.newest_raw()

    def recent(self, since=None):
        """Readings ``(arrival monotonic s, t_ms, adc)`` of the last ~10 s, arrived after ``since``."""
        return self._reader.recent(since)

    @property
    def lines_ok(self):
        return self._reader.lines_ok

    @property
    def lines_dropped(self):
        """Dropped lines by reason (`LineParser.REASONS`)."""
        return self._reader.lines_dropped

    @property
    def counters(self):
        """What the reader saw (`PortReader.counters`: lines_ok, lines_dropped by reason,
        port_errors, reconnects, rebased, bytes) and readings_skipped (newer readings
        superseded older ones before ``read`` took them)."""
        c = self._reader.counters()
        return {"lines_ok": c["lines_ok"], "lines_dropped": c["lines_dropped"],
                "readings_skipped": self._skipped, "port_errors": c["port_errors"],
                "reconnects": c["reconnects"], "rebased": c["rebased"], "bytes": c["bytes"]}

    def close(self):
        reader = getattr(self, "_reader", None)      # None: the constructor failed before it
        if reader is not None:
            reader.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def __repr__(self):
        return f"PotentiometerInput({self.name!r}, {self.calibration})"

