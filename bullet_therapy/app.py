"""The imperative shell of a trial: command-line options -> world, input, loop -> file, summary.

Kept apart from `cli` (argument parsing) and `session` (the loop) so that the GUI can build a
trial from the same options.
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

from .cli import EXIT_OK, EXIT_PROTECTIVE_STOP, UsageError
from .inputs import SimInput
from .progress import ProgressBar
from .session import SessionConfig, TrialLoop
from .session_file import write_new_session, write_session
from .tasks import limit_task, load_task, parse_rom


def _not_yet(option, issue):
    raise UsageError(f"bullet-therapy: {option} is not built yet in this version ({issue})")


LIVE_AUDIO = ("simpleaudio", "sounddevice")


def open_trial_audio(choice, realtime):
    """The audio sink for ``--audio CHOICE`` and whether the trial must then run on the wall
    clock; prints on stderr, in one line, when sound falls back to none and why.

    Beeps played faster than real time mean nothing, so an accelerated headless trial takes
    ``auto`` as ``none``, and naming a live backend makes the trial run in real time.
    """
    from .audio import open_audio

    if choice == "auto" and not realtime:
        print("audio: a headless trial runs faster than real time, so the beeps are scheduled "
              "and logged only (--realtime to hear them, --audio wav for a track)", file=sys.stderr)
        choice = "none"
    sink, message = open_audio(choice)
    if message:
        print(message, file=sys.stderr)
    return sink, realtime or sink.name in LIVE_AUDIO


def trial_options(**overrides):
    """The trial options of the command line with their defaults, as a namespace; keyword
    arguments override them (``trial_options(task="B", seed=3)``). What the GUI and the study
    runner build trials from, so that they mean what the command line means."""
    from .cli import build_parser

    args = build_parser().parse_args(["trial", "--headless"])
    for key, value in overrides.items():
        if not hasattr(args, key):
            raise TypeError(f"trial_options: unknown option {key!r}")
        setattr(args, key, value)
    return args


def build_trial(args, source=None):
    """A ready-to-begin `TrialLoop` for the parsed trial options (see `trial_options`).

    ``source`` overrides the input source that ``args.input`` names (the GUI passes the
    keyboard or slider it binds its events to).
    """
    task = load_task(args.task)
    if source is None:
        source = open_input(args)
    if args.rom is not None:
        task = limit_task(task, parse_rom(args.rom), f"the operator's limits (--rom {args.rom})")
    # A reference task moves the arm; free mode lets the person move it (the compliant
    # functionality test); familiarisation holds the start pose while the participant listens.
    mode = "hold" if task.familiarisation else "therapy" if task.has_reference else "compliant"
    if args.duration is not None and (task.has_reference or task.familiarisation):
        raise UsageError("bullet-therapy: --duration is for free mode; a task runs its own path")
    config = SessionConfig(participant=args.participant, run=args.run, side=args.side,
                           seed=args.seed, input=source.name, audio=args.audio, t_s=args.t_s,
                           operator=args.operator, notes=args.notes, duration_s=args.duration,
                           mode=mode, discomfort_stop=args.discomfort_stop,
                           hold_timeout_s=args.hold_timeout if getattr(args, "headless", False) else None)
    from .world import TherapyWorld  # PyBullet is heavy: imported only when a trial runs

    # The trial's seed drives the simulated participant; the world's only picks IK restarts
    # for its posture before settling (which re-solves it from the checked path), so it is
    # fixed, and a new world for the same set-up is quick (see world._ik_restarts).
    world = TherapyWorld(side=args.side, gui=args.pybullet_gui, seed=0)
    return TrialLoop(task, world, source, config, journal_dir=args.out)


def open_input(args):
    """The input source ``--input`` names. The keyboard and the slider live in the GUI's
    windows, so a headless trial can only take the simulated participant or a board."""
    if args.input == "sim":
        return SimInput(seed=args.seed)
    if args.input.startswith("serial:"):
        from .potentiometer import PotentiometerInput

        return PotentiometerInput(args.input)
    raise UsageError(f"bullet-therapy: --input {args.input} needs the GUI's windows "
                     f"(run `bullet-therapy gui --input {args.input}`); a headless trial takes "
                     f"--input sim or serial:PORT")


def save_trial(loop, out_dir):
    """Write the session file (and, with the ``wav`` sink, ``<stem>.wav`` beside it); returns
    ``(path, arrays, metadata)`` as written. With a journal the file takes the run the journal reserved and
    replaces the journal."""
    arrays, metadata = loop.result()
    cfg = loop.config
    if loop.journal is not None:
        loop.journal.close()
        path = write_session(loop.journal.path.with_suffix(".npz"), arrays, metadata)
        loop.journal.close(remove=True)
    else:
        path = write_new_session(out_dir, cfg.participant, loop.task.label, arrays, metadata, run=cfg.run)
    if loop.audio is not None:
        duration = float(arrays["t"][-1]) if len(arrays["t"]) else 0.0
        if loop.audio.name == "wav":
            loop.audio.save(path.with_suffix(".wav"), duration)   # sample 0 = session time 0
        loop.audio.close(duration)
    return path, arrays, metadata


def run_trial(args):
    if not args.headless:
        raise UsageError("bullet-therapy trial: only --headless is built in this version "
                         "(the trial window comes with the GUI)")
    loop = build_trial(args)
    # A person on a real device lives on the wall clock.
    realtime = args.realtime or args.pybullet_gui or not isinstance(loop.source, SimInput)
    try:
        loop.begin()
        # After the path check, so that a refused task is the only line on stderr.
        loop.audio, realtime = open_trial_audio(args.audio, realtime)
        loop.config.audio = loop.audio.name
        wall0 = time.perf_counter()
        loop.audio.start(wall0)
        bar = ProgressBar(f"task {loop.task.label}", 100.0, " %")
        step = max(1, int(round(0.1 / loop.config.t_s)))
        while not loop.done:
            loop.advance(step)
            if realtime:
                ahead = loop.t - (time.perf_counter() - wall0)
                if ahead > 0:
                    time.sleep(ahead)
            bar.update(100.0 * loop.progress)
        bar.close()
        wall = time.perf_counter() - wall0
    finally:
        loop.world.close()
        loop.source.close()
    path, arrays, _ = save_trial(loop, args.out)
    sim_s = float(arrays["t"][-1]) if len(arrays["t"]) else 0.0
    ending = ""
    if loop.stopped:
        ending = "  PROTECTIVE STOP"
    elif loop.ended:
        ending = f"  ended: {loop.ended}"
    print(f"{path}  duration {sim_s:.1f} s  intensity_score {float(arrays['intensity_score']):.3f}  "
          f"map_score {float(arrays['map_score']):.3f}  map_score_layer {float(arrays['map_score_layer']):.3f}  "
          f"real-time factor {sim_s / max(wall, 1e-9):.1f}x"
          f"{ending}")
    if loop.stopped:
        reason = next((e["detail"] for e in loop.events if e["kind"] == "protective_stop"), "")
        print(f"bullet-therapy: protective stop: {reason} (data saved in {path})", file=sys.stderr)
        return EXIT_PROTECTIVE_STOP
    return EXIT_OK


def run_gui(args):
    """The operator's and participant's windows; with no display, a headless demo trial."""
    if not os.environ.get("DISPLAY") and sys.platform.startswith("linux"):
        print("bullet-therapy: no display (DISPLAY is not set): running a headless demo trial "
              "instead", file=sys.stderr)
        args.headless = True
        Path(args.out).mkdir(parents=True, exist_ok=True)
        return run_trial(args)
    import gui

    return gui.run(args)
