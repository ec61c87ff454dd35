"""A wall clock a test moves on by hand, and the GUI's ticking of a trial's controller with it
(tests/gui/test_controller.py, tests/trials/test_trial_ending.py)."""


class Clock:
    """``clock()`` is ``clock.now``; the test sets it."""

    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def run_for(ctl, clock, seconds, dt=0.05):
    """Move the wall clock on by ``seconds``, ticking every ``dt``; True if the trial ended."""
    ended = False
    for _ in range(int(round(seconds / dt))):
        clock.now += dt
        for _ in range(10):          # a tick takes at most 20 samples: catch up like Tk would
            ran, over = ctl.tick()
            ended |= over
            if not ran:
                break
    return ended
