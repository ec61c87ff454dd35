"""The operator window's logic about its trial, without Tk: what the window forwards events to.

One trial at a time goes through the one lifecycle (`bullet_therapy.trials.trial.Trial`), paced to the
wall clock by `trials.pacing.RealtimeDriver`: the window's ``after()`` calls `tick`, which is
`Trial.tick`, the step of the one run loop every front end shares (the real-time-factor watch,
the stop of an input silent from the start). The controller holds the trial's state (``idle``,
``running``, ``paused``, ``ended``), makes the operator's calls (pause, resume, end, protective
stop, save) in the right order on the loop, the driver and the sink, and never drops a trial:
`save` writes once, a failed write leaves the data in memory (and in the journal) for another
try, and `close` is safe at any time. The window (`operator_window.OperatorApp`) only draws what
it shows and forwards the buttons and keys; a test drives the controller with a fake clock.

An input silent from the start stops the trial as headless (`trials.silent_start`): `tick`
says it is over, `failure` holds the one line the headless trial ends with, and `save`
raises it (a `NotSaved`: nothing was saved), so the window shows it as it shows any trial it
could not save; the trial is closed then (nothing is left to save).

>>> c = TrialController()
>>> c.state, c.loop is None
('idle', True)
"""

from __future__ import annotations

import dataclasses
import time

from ..errors import NotSaved
from ..trials.pacing import RealtimeDriver
from ..trials.silent_start import SilentInput
from ..trials.trial import Trial

__all__ = ["TrialController"]


class TrialController:
    """The trial behind the operator window. ``clock``: the wall clock (tests pass a fake one);
    ``on_sample(loop)``: called after every sample (the window's trail and strip chart);
    ``on_saved(saved)``: after every trial saved (the command prints its summary line);
    ``on_notice(line)``: what a trial has to say as it runs (a trial below real time); every
    notice is also kept in `notices`."""

    def __init__(self, clock=time.perf_counter, on_sample=None, on_saved=None, on_notice=None):
        self.clock = clock
        self.on_sample = on_sample
        self.on_saved = on_saved
        self.on_notice = on_notice
        self.trial = None
        self.driver = None
        self.state = "idle"
        self.saved = None            # trial.Saved of the current trial, once written
        self.save_error = None       # the one-line reason the last save failed
        self.failure = None          # SilentInput: the trial stopped without data to save
        self.saved_paths = []        # every file written, in order
        self.notices = []

    # -- what the window reads ------------------------------------------------------------
    @property
    def loop(self):
        return None if self.trial is None else self.trial.loop

    @property
    def sink(self):
        return None if self.trial is None else self.trial.sink

    @property
    def saved_path(self):
        return None if self.saved is None else self.saved.path

    @property
    def active(self):
        """A trial is running or paused."""
        return self.state in ("running", "paused")

    # -- the operator's calls -------------------------------------------------------------
    def open(self, spec, source=None, sink=None):
        """Open and begin a trial (the path checked, the robot settled, sample 0 logged); the
        clock starts with `go`. Raises BadInput / ValueError / OSError (nothing left open)."""
        self.close()
        trial = Trial.open(spec, source=source, sink=sink, notify=self._notice)
        try:
            trial.begin()
        except BaseException:
            trial.close()
            raise
        self.trial = trial
        self.saved = None
        self.save_error = None
        self.failure = None
        self.driver = RealtimeDriver(trial.loop, clock=self.clock, on_sample=self.on_sample)
        self.state = "running"
        return trial

    def go(self):
        """Session time 0 is now: the driver's clock and the sink's (the first beep, scheduled
        at t = 0 when the trial began, plays now)."""
        self.trial.start(self.driver)

    def tick(self, lookahead_s=0.0):
        """Run the samples due now (`Trial.tick`); returns ``(samples taken, the trial just
        ended)``. An input silent from the start ends it with nothing to save (`failure`)."""
        if self.driver is None:
            return 0, False
        try:
            ran = self.trial.tick(lookahead_s=lookahead_s)
        except SilentInput as e:
            self.failure = e
            self.driver.finish()
            ran = 0
        over = self.active and (self.loop.done or self.driver.ended)
        if over:
            self.state = "ended"
        return ran, over

    def pause(self):
        if self.state != "running":
            return False
        self.driver.pause()
        if self.loop.paused:
            self.state = "paused"
            self.sink.mute(True)
        return self.state == "paused"

    def resume(self):
        if self.state != "paused":
            return False
        self.driver.resume()
        if not self.loop.paused:
            self.state = "running"
            # the session clock stood still: bind it to the wall clock afresh
            self.sink.start(session_t0=self.driver.due_wall(0))
            self.sink.mute(False)
        return self.state == "running"

    def end(self, reason="operator"):
        """End the running trial now (the robot holds where it is); `save` next. A
        ``reason`` that names a signal (``"SIGTERM"``: the window quits on one) records
        ``ended_by: signal``, so that the trial is run again; any other is the operator's."""
        if not self.active:
            return False
        self.trial.interrupt(reason, detail=f"by the {reason}")
        if self.driver is not None:
            self.driver.finish()
        self.state = "ended"
        return True

    def protective_stop(self, reason="operator", fault=False):
        """The robot goes compliant before the next physics step; the data is kept. After a
        saved trial nothing more is logged: the robot just lets go. ``fault``: the window's
        own internal error stopped it (``ended_by: fault``, run again), not a limit or a person."""
        if self.loop is None:
            return False
        if self.saved is None:
            self.loop.protective_stop(reason, fault=fault)
        else:
            self.loop.make_compliant()
        if self.active:
            self.state = "ended"
        return True

    def save(self):
        """Write the trial's session file, once; returns `trial.Saved`. A running trial is
        ended first. Raises `NotSaved` (the data kept for another try; ``save_error`` says
        why). After an input silent from the start there is nothing to save: its
        `SilentInput` (a `NotSaved`) is raised and the trial closed."""
        if self.trial is None:
            return None
        if self.saved is not None:
            return self.saved
        if self.failure is not None:
            failure = self.failure
            self.close()
            self.save_error = str(failure)
            raise failure
        if self.active:
            self.end("operator")
        self.sink.close(self.loop.t)
        try:
            self.saved = self.trial.save()
        except NotSaved as e:
            self.save_error = str(e)
            raise
        self.save_error = None
        self.saved_paths.append(self.saved.path)
        if self.on_saved is not None:
            self.on_saved(self.saved)
        return self.saved

    def file_moved(self, path):
        """The saved file was moved (set aside as ``.stopped`` to repeat a protocol step):
        `saved` and `saved_paths` name it where it is now."""
        if self.saved is None:
            return
        old = self.saved.path
        self.saved_paths[:] = [path if p == old else p for p in self.saved_paths]
        self.saved = dataclasses.replace(self.saved, path=path)

    def stop_driving(self):
        """No more physics and no more samples from here on (after an internal error in a
        tick); the trial stays, to be saved and closed."""
        self.driver = None

    def close(self):
        """Close the trial's parts (world, input, sink); the trial itself is forgotten."""
        if self.trial is not None:
            self.trial.close()
        self.trial = self.driver = None
        self.failure = None
        self.state = "idle"

    def _notice(self, line):
        self.notices.append(line)
        if self.on_notice is not None:
            self.on_notice(line)
