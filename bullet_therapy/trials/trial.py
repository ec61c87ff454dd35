"""One trial, from its typed description to its saved file: `TrialSpec` and `Trial`.

`TrialSpec` is everything a trial is run with (task, arm, participant, run, seed, input,
audio, timing, limits, output folder), built once: by the command line (`spec_from_args`),
by the GUI's set-up, by a study's worker. `Trial` is the one lifecycle around the session loop
that every front end uses:

1. ``Trial.open(spec)`` checks the output folder (a file, or not writable: refused before
   anything runs) and settles the run number (an explicit ``run`` whose session file or live
   journal exists is refused: nothing is ever overwritten), then opens the parts in order:
   the task (and the operator's limits), the world, the input, the audio sink, the journal
   (the recorder the loop writes its samples to), and the loop with all of them, so that the
   first beep at session time 0 reaches the sink like every other;
2. `Trial.begin` checks the path and settles the robot; `Trial.run` runs it as fast as it goes
   or on the wall clock (the GUI drives `Trial.loop` from Tk's ``after()`` instead), and stops
   early when asked (`Trial.interrupt`: Ctrl+C, SIGTERM, the operator's End trial);
3. `Trial.save` writes the session file (and ``<stem>.wav`` with the wav sink): on a clash the
   next free run, said so; a write that fails raises `NotSaved` naming what failed and where the
   data is (the journal), and the data stays in memory for another try;
4. `Trial.close` closes the world, the input and the sink.

`TrialSpec` and its checks live in `bullet_therapy.trials.spec`.
"""

from __future__ import annotations

import math
import os
import signal
import sys
import tempfile
import time
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from ..errors import NotSaved, UsageError
from ..shoulder import asl_to_shoulder_frame
from ..storage.session_file import SessionExistsError, session_path, write_new_session, write_session
from .spec import AUDIO_CHOICES, LIVE_AUDIO, MAX_TRIAL_S, TrialSpec  # noqa: F401 - TrialSpec: its old home

__all__ = ["TrialSpec", "Trial", "Saved", "JournalRecorder", "check_out_dir", "open_input", "open_sink",
           "interrupts_end", "strain_map_record",
           "LIVE_AUDIO", "AUDIO_CHOICES"]

#: Memory of one logged sample (t, three states, two intensities), bytes.
SAMPLE_BYTES = 8 * 12
#: An input silent for this long from the start of a trial stops it (exit 2).
SILENT_START_S = 5.0
#: PyBullet's window shows the elbow's trail and the discomfort this often (session time).
SHOW_EVERY_S = 0.1


@dataclass
class Saved:
    """What `Trial.save` wrote: the file, what it holds, and a note when the run moved."""

    path: Path
    arrays: dict
    metadata: dict
    note: str = ""


def check_out_dir(out):
    """The output folder, created if needed; BadInput (one line) if it is a file or not
    writable, found before a trial runs."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out: {out}: is a file, not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=out, prefix=".write-test-")
        os.close(fd)
        os.unlink(probe)
    except OSError as e:
        raise UsageError(f"--out: {out}: cannot write there ({e.strerror or e})") from None
    return out


def _refuse_taken_run(out, participant, label, run):
    """An explicit run whose session file or live journal exists is refused: files set aside
    (``.broken``, ``.stopped``) and side files (``.wav``, ``.csv``) do not count."""
    path = session_path(out, participant, label, run)
    for p in (path, path.with_suffix(".journal")):
        if p.exists():
            raise UsageError(f"--run {run}: {p} exists (a session is never overwritten; leave out "
                             "--run for the next free run)")


class Trial:
    """The lifecycle of one trial; see the module docstring. Build it with `Trial.open`."""

    def __init__(self, spec, loop, sink, realtime):
        self.spec = spec
        self.loop = loop
        self.sink = sink
        self.realtime = realtime
        self.saved = None
        self.interrupted = None           # "SIGINT", "SIGTERM", ... once asked to stop
        self.wall_s = 0.0
        self._shown_t = -1.0

    @classmethod
    def open(cls, spec, source=None, sink=None, accelerated_audio_note=True):
        """Open a trial's parts in order (see the module docstring).

        ``source``: an input source to use instead of the one ``spec.input`` names (the GUI's
        keyboard and slider); ``sink``: an audio sink instead of the one ``spec.audio`` names.
        Raises BadInput (one line) for anything wrong before the trial runs.
        """
        from ..storage.study_lock import acquire_for

        # into a study folder: its one writer (refused while another live process writes
        # there, before even the write test touches the folder)
        lock = acquire_for(spec.out, f"trial {spec.participant}")
        try:
            out = check_out_dir(spec.out)
            return cls._open(spec, out, lock, source, sink, accelerated_audio_note)
        except BaseException:
            if lock is not None:
                lock.release()
            raise

    @classmethod
    def _open(cls, spec, out, lock, source, sink, accelerated_audio_note):
        from .loop import TrialLoop
        from .spec import session_config
        from ..tasks import limit_task, load_task, parse_rom

        task = load_task(spec.task)
        if spec.rom is not None:
            task = limit_task(task, parse_rom(spec.rom), f"the operator's limits (--rom {spec.rom})")
        if spec.run is not None:
            _refuse_taken_run(out, spec.participant, task.label, spec.run)
        if spec.duration_s is not None and (task.has_reference or task.familiarisation):
            raise UsageError("bullet-therapy: --duration is for free mode; a task runs its own path")
        length = spec.duration_s if spec.duration_s is not None else task.duration_s
        if length > MAX_TRIAL_S:
            n = length / spec.t_s
            raise UsageError(f"{task.source}: the trial would last {length:.4g} s ({n:.3g} samples, about "
                             f"{n * SAMPLE_BYTES / 2 ** 20:.3g} MB); the limit is {MAX_TRIAL_S:g} s")
        if spec.pybullet_gui and sys.platform.startswith("linux"):
            from ..sim.display_probe import gl_display_problem

            problem = gl_display_problem()      # before p.connect(p.GUI), which can end the process
            if problem:
                raise UsageError(f"--pybullet-gui: {problem}")
        patient = None
        if spec.patient is not None:
            from ..patient import load_patient

            patient = load_patient(spec.patient)
            if source is not None or spec.input != "sim":
                used = source.name if source is not None else spec.input
                raise UsageError(f"--patient: a simulated patient presses for themselves; it cannot be "
                                 f"used with the human input {used!r} (leave --input at sim)")
            if spec.audio == "auto":
                spec = spec.replace(audio="none")     # a patient feels; no beeps to play
        strain_map = strain_map_record(spec.strain_map)
        gh_offset_mm = spec.gh_offset_mm if spec.gh_offset_mm is not None else (
            patient.gh_offset_mm if patient is not None else (0.0, 0.0, 0.0))
        opened = []
        try:
            if source is None:
                source = open_input(spec, patient)
                opened.append(source)
            realtime = spec.realtime or spec.pybullet_gui or source.name != "sim"
            if sink is None:
                sink, realtime = open_sink(spec.audio, realtime, spec.volume, accelerated_audio_note)
                opened.append(sink)
            config = session_config(spec, task, spec.run, source, sink, strain_map)
            from ..sim.world import TherapyWorld  # PyBullet is heavy: imported only when a trial runs

            # The trial's seed drives the simulated participant; the world's only picks IK
            # restarts for its posture before settling (which re-solves it from the checked
            # path), so it is fixed, and a new world for the same set-up is quick.
            from ..sim.world import HumanArm

            human = None
            if any(gh_offset_mm):
                human = HumanArm.with_elbow_distance(gh_offset_m=tuple(
                    float(v) / 1000.0 for v in asl_to_shoulder_frame(gh_offset_mm, spec.side)))
            world = TherapyWorld(side=spec.side, gui=spec.pybullet_gui, seed=0, human=human,
                                 panels=spec.pybullet_panels, renderer=spec.renderer)
            opened.append(world)
            loop = TrialLoop(task, world, source, config, audio=sink, recorder=JournalRecorder(out, lock))
        except BaseException:
            for part in reversed(opened):
                _close_quietly(part)
            raise
        return cls(spec, loop, sink, realtime)

    # -- running ------------------------------------------------------------------------
    def begin(self, progress=None):
        """With ``spec.calibrate_shoulder``, fit the GH centre first (`calibrate_shoulder`);
        then check the path, settle the robot at the start pose, log t = 0 (the first beep);
        with PyBullet's window, draw the task's path in it."""
        if self.spec.calibrate_shoulder:
            self.calibrate_shoulder(progress)
        self.loop.begin()
        if getattr(self.loop.world, "gui", False):
            self.loop.world.show_path(self.loop.task.path(1.0))

    def calibrate_shoulder(self, progress=None):
        """Before the task: the robot moves the braced arm slowly about the start pose and fits
        the GH centre from its own encoders (`bullet_therapy.gh_calibration`, SCoRE); the
        fitted centre then replaces the nominal one everywhere, and `begin` checks the path's
        reachability against it. Nothing is logged. The protective-stop limits watch the
        motion. A fit the data contradict, an unreachable motion or a stop: `CalibrationError`
        (a BadInput: one line, exit 2), before the task starts. Returns the `gh_calibration` metadata."""
        from ..gh_calibration import CalibrationError
        from ..reachability import UnreachableError
        from ..safety import LimitMonitor

        world, task = self.loop.world, self.loop.task
        monitor = LimitMonitor(self.loop.config.limits)

        def watch(cal):
            reason = monitor.update(cal.t, *world.safety_readings())
            if reason is not None:
                world.set_mode("compliant")
                raise CalibrationError(f"--calibrate-shoulder: protective stop during the calibration motion: "
                                       f"{reason}")

        try:
            world.calibrate_shoulder(task.start_deg, rom_deg=task.rom_deg, on_sample=watch, progress=progress)
        except CalibrationError as e:
            if str(e).startswith("--calibrate-shoulder"):
                raise
            raise CalibrationError(f"--calibrate-shoulder: {e}") from None
        except UnreachableError as e:
            raise CalibrationError(f"--calibrate-shoulder: the calibration motion is out of reach: {e}") from None
        return world.gh_calibration

    def interrupt(self, why):
        """Stop at the next sample, as the operator's End trial does (saved; ``why`` is logged)."""
        if self.interrupted is None:
            self.interrupted = str(why)
        if not self.loop.done:
            self.loop.end(str(why))

    def run(self, progress=None, step_s=0.1):
        """Run to the end (or to an `interrupt`): as fast as it goes, or on the wall clock when
        ``realtime``; ``progress(fraction)`` after every ``step_s`` of session time.

        An input device that has not given a second's worth of readings by `SILENT_START_S`
        into the trial (the robot holds, the trial could never end) stops it: `UsageError`
        naming the device and what it heard (exit 2); its journal is removed. A fault after
        data has flowed stays an event (the watchdog holds the robot until it is back)."""
        loop = self.loop
        wall0 = time.perf_counter()
        self.sink.start(wall0)
        step = max(1, int(round(step_s / loop.config.t_s)))
        # the last sample of each step is looked at: a second's worth of steps with a reading
        readings, enough = 0, max(1, int(round(1.0 / (step * loop.config.t_s))))
        pace = RealtimeFactor() if self.realtime else None
        while not loop.done:
            loop.advance(step)
            self.show_3d()
            if pace is not None:
                slow = pace.update(time.perf_counter() - wall0, loop.t)
                if slow is not None:
                    loop.event("realtime_factor_low", f"{slow:.2f}x over {RealtimeFactor.WINDOW_S:g} s")
                    print(f"bullet-therapy: the trial runs at {slow:.2f}x real time (the 3-D window or the "
                          "machine cannot keep up); the session clock stays the samples' own, so the data "
                          "is right, but the participant's experience is slowed", file=sys.stderr)
            if readings < enough:
                i = loop.last.get("intensity", math.nan)
                readings += i == i
                if readings < enough and loop.t > SILENT_START_S:
                    self._silent_from_the_start()
            if self.realtime:
                ahead = loop.t - (time.perf_counter() - wall0)
                if ahead > 0:
                    time.sleep(ahead)
            if progress is not None:
                progress(loop.progress)
        self.wall_s = time.perf_counter() - wall0

    def show_3d(self):
        """With PyBullet's window: the estimated elbow's trail and the discomfort pressed, at
        most every `SHOW_EVERY_S` of session time (the world draws them)."""
        loop = self.loop
        if not getattr(loop.world, "gui", False) or not loop.last:
            return
        if loop.t - self._shown_t < SHOW_EVERY_S:
            return
        self._shown_t = loop.t
        loop.world.show_state(loop.last["alpha_hat"], loop.last["intensity"])

    def _silent_from_the_start(self):
        source = self.loop.source
        counts = getattr(source, "counters", None)
        counts = counts() if callable(counts) else counts
        heard = ""
        if isinstance(counts, dict):
            flat = {}
            for k, v in counts.items():
                flat.update({f"{k} {kk}": vv for kk, vv in v.items()} if isinstance(v, dict) else {k: v})
            heard = f" (heard: {', '.join(f'{k} {v}' for k, v in flat.items() if v) or 'nothing'})"
        self.loop.recorder.close(remove=True)
        raise UsageError(f"{source.name}: no reading to speak of in the first {SILENT_START_S:g} s of the "
                         f"trial{heard}; "
                         "the trial was stopped and nothing saved: check the board and its cable")

    # -- saving -------------------------------------------------------------------------
    def save(self):
        """Write the session file (once; again after a failed try). Returns `Saved`.

        The file takes the run its journal reserved; if that name was taken meanwhile, the
        next free run (the note says so). A write that fails raises `NotSaved`: the data
        stays in memory (call again) and in the journal, whose path the message names.
        """
        if self.saved is not None:
            return self.saved
        loop = self.loop
        arrays, metadata = loop.result()
        rec = loop.recorder
        try:
            rec.flush(loop)
        except OSError:
            pass                   # the journal is best effort; the file below is the point
        want = rec.path.with_suffix(".npz") if rec.path is not None else None
        note = ""
        try:
            try:
                if want is None:
                    raise SessionExistsError(loop.config.participant, None, "no journal")
                path = write_session(want, arrays, metadata)
            except SessionExistsError:
                path = write_new_session(self.spec.out, loop.config.participant, loop.task.label,
                                         arrays, metadata)
                if want is not None:
                    note = f"{want.name} appeared meanwhile: saved as {path.name} instead"
            if self.sink.name == "wav":
                duration = float(arrays["t"][-1]) if len(arrays["t"]) else 0.0
                self.sink.save(path.with_suffix(".wav"), duration)   # sample 0 = session time 0
        except OSError as e:
            kept = (f"the data is kept in {rec.path} (bullet-therapy recover {rec.path})"
                    if rec.path is not None and rec.path.exists() else "the data is kept in memory only")
            raise NotSaved(f"bullet-therapy: could not write the session file in {self.spec.out} "
                           f"({e.strerror or e}); {kept}") from None
        rec.close(remove=True)
        self.saved = Saved(path, arrays, metadata if path == want else {**metadata, "run": _run_of(path)},
                           note)
        return self.saved

    def close(self):
        """Close the world, the input and the sink (also after a failure)."""
        duration = self.loop.t
        _close_quietly(self.loop.world)
        _close_quietly(self.loop.source)
        try:
            self.sink.close(duration)
        except Exception:  # noqa: BLE001 - closing must never hide what happened before
            pass
        self.loop.recorder.close(remove=False)


class RealtimeFactor:
    """Whether a trial on the wall clock keeps real time: `update` (wall s, session s) returns
    the factor once, the first time it has stayed below `THRESHOLD` over `WINDOW_S` of wall
    time (a sustained slowness, not one stall), else None."""

    WINDOW_S = 5.0
    THRESHOLD = 0.95

    def __init__(self):
        self._history = []
        self.reported = False

    def update(self, wall_s, session_s):
        self._history.append((wall_s, session_s))
        while len(self._history) > 2 and wall_s - self._history[1][0] >= self.WINDOW_S:
            self._history.pop(0)
        w0, s0 = self._history[0]
        if self.reported or wall_s - w0 < self.WINDOW_S:
            return None
        factor = (session_s - s0) / (wall_s - w0)
        if factor < self.THRESHOLD:
            self.reported = True
            return factor
        return None


def strain_map_record(path):
    """``--strain-map FILE`` as the session file records it, ``{path, sha256}`` (None: none).

    Every front end records it, a headless trial too (it has no window to show the map in:
    the record says which strain map the trial was run beside). The file is read and checked
    (`strain_map.read_strain_map`) before anything runs; one that cannot be read is a
    `strain_map.StrainMapError`, one line naming the file (exit 2)."""
    if path is None:
        return None
    import hashlib

    from ..storage.strain_map import StrainMapError, read_strain_map

    read_strain_map(path)
    try:
        digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError as e:
        raise StrainMapError(f"{path}: strain map: cannot read it ({e.strerror or type(e).__name__})") from None
    return {"path": os.path.abspath(path), "sha256": digest}


def _run_of(path):
    from ..storage.session_file import parse_session_name

    parsed = parse_session_name(Path(path).name)
    return parsed[2] if parsed else None


def _close_quietly(part):
    close = getattr(part, "close", None)
    if close is not None:
        try:
            close()
        except Exception:  # noqa: BLE001
            pass


@contextmanager
def interrupts_end(on_signal):
    """While inside, SIGINT and SIGTERM call ``on_signal(name)`` instead of killing the process
    (the caller ends its trial at the next sample and saves it); the old handlers come back
    afterwards."""
    old = {}

    def handler(signum, frame):
        on_signal(signal.Signals(signum).name)

    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            old[sig] = signal.signal(sig, handler)
        except ValueError:         # not the main thread: nothing to install
            pass
    try:
        yield
    finally:
        for sig, h in old.items():
            signal.signal(sig, h)


def open_input(spec, patient=None):
    """The input source ``spec.input`` names. The keyboard and the slider live in the GUI's
    windows (it hands them to `Trial.open`), so on its own a trial takes the simulated
    participant (or ``patient``, a simulated patient) or a board."""
    if patient is not None:
        from ..devices.inputs.base import PatientInput

        return PatientInput(patient, seed=spec.seed)
    if spec.input == "sim":
        from ..devices.inputs.base import SimInput

        return SimInput(seed=spec.seed)
    if spec.input.startswith("serial:"):
        from ..devices.inputs.serial import PotentiometerInput

        return PotentiometerInput(spec.input)
    raise UsageError(f"bullet-therapy: --input {spec.input}: the keyboard and the slider are in the "
                     "GUI's windows (bullet-therapy gui, with a display); a headless trial "
                     "takes --input sim or serial:PORT")


def open_sink(choice, realtime, volume=1.0, note=True):
    """The audio sink for ``choice`` and whether the trial must then run on the wall clock;
    says on stderr, in one line, when sound falls back to none and why.

    Beeps played faster than real time mean nothing, so an accelerated trial takes ``auto``
    as ``none``, and naming a live backend makes the trial run in real time.
    """
    from ..devices.audio import open_audio

    if choice == "auto" and not realtime:
        if note:
            print("audio: a headless trial runs faster than real time, so the beeps are scheduled "
                  "and logged only (--realtime to hear them, --audio wav for a track)", file=sys.stderr)
        choice = "none"
    sink, message = open_audio(choice, volume=volume)
    if message:
        print(message, file=sys.stderr)
    return sink, realtime or sink.name in LIVE_AUDIO


class JournalRecorder:
    """Where the session loop's samples go while it runs: an append-only journal in ``out``
    (`bullet_therapy.trials.journal`), at least every second of session time, so that a kill loses
    about a second. The loop hands it what it logged; it owns the file."""

    def __init__(self, out, lock=None):
        self.out = Path(out)
        self.lock = lock                 # the study folder's (`study_lock`), given back on close
        self.journal = None
        self._done = [0, 0, 0]           # samples, onsets, events already written

    @property
    def path(self):
        return None if self.journal is None else self.journal.path

    def open(self, loop):
        """Create the journal (reserving the run number) when the trial begins; returns the run."""
        from .journal import Journal
        from .loop import SAMPLE_COLUMNS

        self.journal = Journal.create(
            self.out, loop.config.participant, loop.task.label,
            {"metadata": loop.metadata(), "task": loop.task.to_dict(),
             "n_columns": sum(SAMPLE_COLUMNS.values())}, sum(SAMPLE_COLUMNS.values()),
            run=loop.config.run)
        return self.journal.run

    def flush(self, loop):
        """Append what the loop logged since the last flush."""
        if self.journal is None or self.journal.closed:
            return
        rows, onsets, events, done = loop.logged_since(self._done)
        self.journal.append(rows, onsets, events)
        self._done = done

    def close(self, remove=False):
        try:
            if self.journal is not None:
                self.journal.close(remove=remove)
        finally:
            if self.lock is not None:
                self.lock.release()


