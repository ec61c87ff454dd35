"""``--input serial:PORT``: the paper's handheld spring-return potentiometer on a microcontroller.

The paper (Sec. II-C) reads discomfort from a handle with a spring-return linear potentiometer:
0 % when the button is fully extended (released), 100 % when it is fully pushed in, linear in
between. Here the potentiometer's wiper goes to A0 of an Arduino-class board running
``assets/firmware/discomfort_button/discomfort_button.ino``, which prints one ``t_ms,adc``
line per sample at 100 Hz, 115200 baud.

One module per part:

- ``protocol.py``: the line format and `LineParser` (bytes -> readings; anything that is not a
  valid line is dropped and counted by reason, never raised);
- ``port.py``: naming the port (``serial:PORT``, ``serial:auto``, `resolve_port`), which board
  is on it (`board_key`), and `PortReader`, the thread that reads and reopens it;
- ``calibration.py``: a board's `Calibration` and the file it is saved in
  (`CALIBRATION_SCHEMA`, `load_calibration`, `save_calibration`);
- ``potentiometer.py``: `PotentiometerInput`, the `~bullet_therapy.devices.inputs.base.InputSource`
  (the fault state, NaN while faulted, the events);
- ``guided_calibration.py``: `calibrate`, the two-step procedure (the command
  ``bullet-therapy calibrate serial:PORT`` is `bullet_therapy.commands.calibrate`).

pyserial is imported in this package only.

Example (needs a board)::

    src = PotentiometerInput("serial:auto")     # or "serial:/dev/ttyACM0", "serial:COM3"
    i = src.read(t)                             # in [0, 1], NaN while faulted
    for kind, detail in src.poll_events(): ...
    src.close()
"""

from __future__ import annotations

from .calibration import (CALIBRATION_SCHEMA, CONFIG_ENV, DEFAULT_CALIBRATION, MIN_SPAN, Calibration,
                          calibration_path, load_calibration, save_calibration)
from .guided_calibration import calibrate
from .port import BOARD_VIDS, PortReader, board_key, list_ports, resolve_port
from .potentiometer import PotentiometerInput
from .protocol import ADC_MAX, BAUDRATE, MAX_LINE, T_MS_MAX, LineParser

__all__ = [
    "ADC_MAX", "BAUDRATE", "MAX_LINE", "T_MS_MAX", "LineParser",
    "BOARD_VIDS", "PortReader", "board_key", "list_ports", "resolve_port",
    "CALIBRATION_SCHEMA", "CONFIG_ENV", "DEFAULT_CALIBRATION", "MIN_SPAN", "Calibration",
    "calibration_path", "load_calibration", "save_calibration",
    "PotentiometerInput", "calibrate",
]
