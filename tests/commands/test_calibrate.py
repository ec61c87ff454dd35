"""``bullet-therapy calibrate``'s console side (`bullet_therapy.commands.calibrate`) against a
fake board on a real pseudo-terminal: the steps on stderr, Enter (or a timer) on stdin."""

import io

import pytest

from bullet_therapy.commands.calibrate import run_calibrate_command
from bullet_therapy.devices.inputs.serial import Calibration, load_calibration
from bullet_therapy.errors import BadInput

# no real calibration file, no real serial ports (tests/conftest.py)
pytestmark = pytest.mark.usefixtures("config_dir")


class _Console(io.StringIO):
    """stderr of the calibrate command; the fake person presses when told to."""

    def __init__(self, board):
        super().__init__()
        self.board = board

    def write(self, s):
        if "PRESS" in s:
            self.board.value = 30
        return super().write(s)


class _Terminal(io.StringIO):
    """A stdin that is a terminal: Enter is a line, the end of input an empty read."""

    def isatty(self):
        return True


@pytest.mark.slow
def test_the_calibrate_command_runs_on_a_timer_without_a_terminal(board, config_dir):
    board.value = 1000                     # wired the other way round: rest is high
    out = _Console(board)
    status = run_calibrate_command(f"serial:{board.path}", stdin=io.StringIO(""), out=out,
                                   step_wait_s=0.1, collect_s=0.2, settle_s=0.05)
    assert status == 0
    assert "stdin is not a terminal" in out.getvalue()
    assert load_calibration(f"port:{board.path}") == Calibration(1000, 30)


@pytest.mark.slow
def test_on_a_terminal_each_step_waits_for_enter_and_the_end_of_input_cancels(board, config_dir):
    board.value = 1000
    out = _Console(board)
    status = run_calibrate_command(f"serial:{board.path}", stdin=_Terminal("\n\n"), out=out,
                                   collect_s=0.2, settle_s=0.05)
    assert status == 0
    assert out.getvalue().count("Press Enter when ready.") == 2
    assert "Saved port:" in out.getvalue()
    assert load_calibration(f"port:{board.path}") == Calibration(1000, 30)

    (config_dir / "calibration.json").unlink()
    board.value = 1000
    with pytest.raises(BadInput, match=r"^calibration cancelled \(end of input\); nothing saved$"):
        run_calibrate_command(f"serial:{board.path}", stdin=_Terminal("\n"), out=_Console(board),
                              collect_s=0.2, settle_s=0.05)
    assert not (config_dir / "calibration.json").exists()
