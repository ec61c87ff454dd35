"""A fake potentiometer board on a real pseudo-terminal, for the serial tests."""

import os
import threading
import time
import tty


class FakeBoard:
    """A pty pair plus a 100 Hz writer thread; ``path`` is a symlink to the slave side."""

    def __init__(self, tmp_path, value=512, rate_hz=100.0):
        self.path = str(tmp_path / "ttyFAKE")
        self.value = value
        self.period = 1.0 / rate_hz
        self.t0 = time.monotonic()
        self.last_write = None
        self._lock = threading.Lock()
        self._running = threading.Event()
        self._stop = threading.Event()
        self._plug()
        self._running.set()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _plug(self):
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        tmp = self.path + ".new"
        os.symlink(os.ttyname(slave), tmp)
        os.replace(tmp, self.path)
        self.master, self.slave = master, slave

    def write(self, data):
        with self._lock:
            if self.master is None:
                return
            view = memoryview(data)
            while view:
                try:
                    view = view[os.write(self.master, view):]
                except BlockingIOError:
                    time.sleep(0.001)
            self.last_write = time.monotonic()

    def line(self, value=None):
        t_ms = int(1000 * (time.monotonic() - self.t0))
        return f"{t_ms},{self.value if value is None else value}\r\n".encode()

    def _run(self):
        nxt = time.monotonic()
        while not self._stop.is_set():
            if self._running.is_set():
                self.write(self.line())
            nxt += self.period
            time.sleep(max(0.0, nxt - time.monotonic()))

    def pause(self):
        """Stop writing (the sketch hangs, or the cable is loose), after the current line."""
        with self._lock:
            self._running.clear()
        return self.last_write

    def resume(self):
        self._running.set()

    def unplug(self):
        """The port disappears: the pty is closed (the reader's next read fails with EIO)."""
        with self._lock:
            self._running.clear()
            os.close(self.master)
            os.close(self.slave)
            self.master = self.slave = None
        return time.monotonic()

    def replug(self):
        """A new pty behind the same path, writing again."""
        with self._lock:
            self._plug()
        self._running.set()

    def close(self):
        self._stop.set()
        self._thread.join(1.0)
        with self._lock:
            if self.master is not None:
                os.close(self.master)
                os.close(self.slave)
                self.master = None

