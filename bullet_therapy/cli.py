"""The command line (DESIGN.md section 7): ``bullet-therapy`` = ``python run_app.py``.

Exit statuses (`bullet_therapy.errors`): 0 done, 2 bad usage or bad input (one line on
stderr, no traceback), 3 a headless trial ended by a protective stop (data saved), 4 the trial
ran but its file could not be written, 130 / 143 ended by SIGINT / SIGTERM (data saved),
1 internal error. Nothing imports this module: it is the top of the program.
"""

from __future__ import annotations

import argparse
import os
import sys
import traceback

from .errors import (EXIT_INTERNAL, EXIT_NOT_SAVED, EXIT_OK, EXIT_PROTECTIVE_STOP,  # noqa: F401
                     EXIT_SIGINT, EXIT_SIGTERM, EXIT_USAGE, BadInput, NotSaved, UsageError)

SUBCOMMANDS = ("gui", "trial", "study", "analyze", "replay", "recover", "calibrate", "export",
               "compare", "import-bids")


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        # argparse would print the whole usage block; one line naming the argument is clearer.
        raise UsageError(f"{self.prog}: {message} (see {self.prog} --help)")


def _number(convert, accept, wanted):
    """An argparse type: ``convert`` the text, keep it if ``accept(value)``, else say that
    ``wanted`` was expected (argparse names the option)."""
    def parse(text):
        try:
            v = convert(text)
        except ValueError:
            v = None
        if v is None or not accept(v):
            raise argparse.ArgumentTypeError(f"expected {wanted}, got {text!r}")
        return v
    return parse


_positive_float = _number(float, lambda v: 0 < v < float("inf"), "a positive number")
_nonneg_int = _number(int, lambda v: v >= 0, "a whole number >= 0")
_positive_int = _number(int, lambda v: v >= 1, "a whole number >= 1")
_level = _number(float, lambda v: 0 < v <= 1, "a level in (0, 1]")
_nonneg_float = _number(float, lambda v: 0 <= v < float("inf"), "a number >= 0")


def _gh_offset(text):
    parts = text.split(",")
    try:
        v = tuple(float(x) for x in parts)
    except ValueError:
        v = ()
    import math

    if len(v) != 3 or not all(math.isfinite(x) for x in v):
        raise argparse.ArgumentTypeError(f"expected three numbers A,S,L in mm (e.g. 10,-5,0), got {text!r}")
    return v


#: Options whose value may itself start with "-" (a negative number first): argparse would
#: take ``--gh-offset-mm -50,0,0`` for an option without its value.
_NEGATIVE_VALUE_OPTIONS = ("--gh-offset-mm",)


def _join_negative_values(argv):
    """``--gh-offset-mm -50,0,0`` as ``--gh-offset-mm=-50,0,0``, which argparse reads as one
    argument; anything after ``--`` is left alone."""
    out, i = [], 0
    while i < len(argv):
        a = argv[i]
        if a == "--":
            return out + argv[i:]
        if a in _NEGATIVE_VALUE_OPTIONS and i + 1 < len(argv) and argv[i + 1].startswith("-") \
                and _looks_numeric(argv[i + 1]):
            out.append(f"{a}={argv[i + 1]}")
            i += 2
            continue
        out.append(a)
        i += 1
    return out


def _looks_numeric(text):
    try:
        float(text.split(",")[0])
    except ValueError:
        return False
    return True


def _input_source(text):
    if text in ("keyboard", "slider", "sim") or (text.startswith("serial:") and len(text) > 7):
        return text
    raise argparse.ArgumentTypeError(
        f"expected keyboard, slider, sim or serial:PORT (e.g. serial:/dev/ttyACM0, serial:auto), got {text!r}")


def _serial_port(text):
    if text.startswith("serial:") and len(text) > 7:
        return text
    raise argparse.ArgumentTypeError(
        f"expected serial:PORT or serial:auto (e.g. serial:/dev/ttyACM0), got {text!r}")


def _trial_options(p):
    g = p.add_argument_group("trial options")
    g.add_argument("--task", default="A",
                   help="A, B, C (the paper's tasks, easiest to hardest), free (no reference: the "
                        "compliant functionality test), fam (familiarisation: learn the beep rate, "
                        "measure gain and delay), or the path of a task JSON file (format in the "
                        "docs/formats.md). Default: A")
    g.add_argument("--input", default="sim", type=_input_source, metavar="SOURCE",
                   help="the participant's button: keyboard, slider (on-screen), sim (the simulated "
                        "participant), or serial:PORT / serial:auto (a potentiometer board). Default: sim")
    g.add_argument("--audio", default="auto", choices=("auto", "simpleaudio", "sounddevice", "wav", "none"),
                   help="how the discomfort-emulating beeps are played: auto picks the best that works; "
                        "wav writes <stem>.wav beside the session file; none only logs the schedule. Default: auto")
    g.add_argument("--side", default="left", choices=("left", "right"),
                   help="the treated arm (the paper used the left). Default: left")
    g.add_argument("--participant", default="01", metavar="ID",
                   help="participant id, used in the file name sub-<ID>_... Default: 01")
    g.add_argument("--run", type=_positive_int, default=None, metavar="K",
                   help="run number in the file name; default: the next free one (never overwrites)")
    g.add_argument("--seed", type=_nonneg_int, default=0, metavar="N",
                   help="seed of the simulated participant and the simulation. Default: 0")
    g.add_argument("--duration", type=_positive_float, default=None, metavar="S",
                   help="trial length in seconds for free mode (tasks run their own path). Default: the path's length")
    g.add_argument("--t-s", type=_positive_float, default=0.01, metavar="S", dest="t_s",
                   help="sampling time of the map and the log, s. Default: 0.01")
    g.add_argument("--realtime", action="store_true",
                   help="pace a headless trial to the wall clock (implied by a real input device)")
    g.add_argument("--pybullet-gui", action="store_true",
                   help="open PyBullet's own 3-D window, paced to real time (needs an X display with GLX "
                        "and a 24-bit visual)")
    g.add_argument("--pybullet-panels", action="store_true",
                   help="with --pybullet-gui: show the window's own side panels too")
    g.add_argument("--renderer", default="auto", choices=("auto", "egl", "tiny"),
                   help="what draws the operator window's 3-D view: egl (PyBullet's OpenGL renderer in an "
                        "EGL context, no window needed), tiny (TinyRenderer, on the CPU), or auto (EGL on a "
                        "hardware GL, else TinyRenderer, which is faster than a software GL). With "
                        "--pybullet-gui its window's OpenGL draws it. Default: auto")
    g.add_argument("--patient", default=None, metavar="FILE",
                   help="a simulated patient (JSON; format in docs/patient_format.md) who feels a latent "
                        "discomfort field and presses it: no beeps (--audio none by default); not with a "
                        "human input")
    g.add_argument("--gh-offset-mm", type=_gh_offset, default=None, metavar="A,S,L",
                   help="simulation: the person's true GH centre displaced anterior, superior, lateral (mm) "
                        "from where the robot assumes it (overrides a patient file's)")
    g.add_argument("--calibrate-shoulder", action="store_true",
                   help="before the task, move the arm about the start pose and fit the GH centre "
                        "(functional joint-centre method); the fitted centre is then used everywhere")
    g.add_argument("--discomfort-stop", type=_level, default=None, metavar="LEVEL",
                   help="hold the robot when the input stays at or above LEVEL (0-1) for 0.5 s")
    g.add_argument("--hold-timeout", type=_positive_float, default=5.0, metavar="S",
                   help="a headless discomfort hold that has held still (backed off) longer than this ends "
                        "the trial (saved). Default: 5")
    g.add_argument("--hold-delay", type=_nonneg_float, default=None, metavar="S",
                   help="the participant's response delay (their familiarisation's), for --discomfort-stop: "
                        "the hold backs off to where the robot was this long before the press reached the "
                        "level. Default: 1.4")
    g.add_argument("--hold-gain", type=_positive_float, default=None, metavar="G",
                   help="the participant's press gain at the level (their familiarisation's, "
                        "safety.gain_at_level): the level is compared with press / gain. Default: 0.7")
    g.add_argument("--hold-margin", type=_nonneg_float, default=None, metavar="S",
                   help="how much further back than one delay the hold goes, s. Default: 1")
    g.add_argument("--rom", default=None, metavar="LIMITS",
                   help='operator limits narrower than the anatomical ranges, e.g. "SE<=110,PE>=0"')
    g.add_argument("--out", default="runs", metavar="DIR",
                   help="folder for the session files. Default: runs")
    g.add_argument("--operator", default="", help="operator's name or initials, stored in the file")
    g.add_argument("--notes", default="", help="free-text notes stored in the file")
    g.add_argument("--strain-map", default=None, metavar="FILE",
                   help="a strain map in the partner group's layout (.npy [AR][PE][SE], 48 x 45 x 36 on the "
                        "4 deg grid AR -90..98, PE -20..156, SE 0..140), shown normalised beside the "
                        "discomfort map, and combined with it")


def build_parser():
    top = _Parser(
        prog="bullet-therapy",
        description="Discomfort maps for robotic shoulder physiotherapy (simulated KUKA LBR iiwa 7 "
                    "R800). Without a subcommand the operator GUI opens.",
    )
    sub = top.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)

    p = sub.add_parser("gui", help="the operator's and participant's windows (default)",
                       description="Open the operator window (and the participant window).")
    _trial_options(p)
    p.add_argument("--autostart", action="store_true", help="start the trial at once, no dialog")

    p = sub.add_parser("trial", help="run one trial", description="Run one trial and save its session file.")
    _trial_options(p)
    p.add_argument("--headless", action="store_true", help="no window: print one summary line on stdout")

    p = sub.add_parser("study", help="run a whole simulated study",
                       description="Familiarisation, then each task K times, for N simulated participants. "
                                   "At most 1,000 participants and 1,000 patients. One writer at a time: "
                                   "the study holds DIR/.lock while it runs (a second one is refused). "
                                   "Ctrl+C or SIGTERM stops handing out trials at once (exit 130 / 143); "
                                   "the same command resumes.")
    p.add_argument("--participants", type=_nonneg_int, default=0, metavar="N",
                   help="how many simulated participants (ids 01, 02, ...), at most 1,000. Default: 0 "
                        "(then give --patients)")
    p.add_argument("--patients", type=_nonneg_int, default=0, metavar="N",
                   help="how many simulated patients (P01, P02, ...; bullet_therapy.patient.COHORT), at most "
                        "1,000: familiarisation, each task K times, then each again with --calibrate-shoulder. "
                        "Default: 0")
    p.add_argument("--calibrate-shoulder", action="store_true",
                   help="fit the GH centre before every participant's trial (a patient's raw trials are never "
                        "calibrated: their calibrated twins are)")
    p.add_argument("--repetitions", type=_positive_int, required=True, metavar="K",
                   help="how many times each participant runs each task (the paper: 5)")
    p.add_argument("--tasks", default="A,B,C", help="comma-separated, run in this order. Default: A,B,C")
    p.add_argument("--out", required=True, metavar="DIR",
                   help="the study folder (sub-<id>/ folders, the plan study.json, one line per trial in "
                        "study.jsonl); running again resumes it (a changed trial option is refused)")
    p.add_argument("--redo", action="store_true",
                   help="run every planned trial again: the files there, study.json and study.jsonl are "
                        "renamed <name>.redo (never deleted); the options given may differ from the old ones")
    p.add_argument("--seed", type=_nonneg_int, default=0, metavar="N",
                   help="seed of the cohort and of every trial. Default: 0")
    p.add_argument("--audio", default="none", choices=("auto", "simpleaudio", "sounddevice", "wav", "none"),
                   help="a study runs faster than real time: wav (a track beside each file) or none. "
                        "Default: none")
    p.add_argument("--side", default="left", choices=("left", "right"),
                   help="the treated arm of every participant. Default: left")
    p.add_argument("--jobs", type=_positive_int, default=1, metavar="J",
                   help="participants run in J parallel processes. Default: 1")

    p = sub.add_parser("analyze", help="Table I and figures from a folder of sessions",
                       description="Scores, Table I, Figs. 6-7 and delay-compensated maps.")
    p.add_argument("dir", metavar="DIR", help="folder of session files (searched recursively)")
    p.add_argument("--out", required=True, metavar="REPORT_DIR",
                   help="where table1.csv/.md, the figures and the delay-compensated copies go")
    p.add_argument("--fig4", nargs="*", default=None, metavar="FILE",
                   help="also a Fig. 4-style figure per trial: all trials, or those whose file name "
                        "contains one of the given parts")
    p.add_argument("--delay-source", choices=("fam", "response"), default="fam",
                   help="delay to compensate: the participant's from their familiarisation file "
                        "(measured on another trial; a participant without one is not compensated), "
                        "or each trial's own response delay (fitted on the trial it corrects). "
                        "Default: fam")
    p.add_argument("--strain-map", default=None, metavar="FILE",
                   help="also strain.png: the discomfort map, this strain map (partner layout, "
                        "normalised), their combination (max), maximum over AR, per task")

    p = sub.add_parser("replay", help="play a recorded trial back in the GUI",
                       description="Play a recorded trial back: the map growing, the trail, the input. "
                                   "At the end the window stays open (a person is looking at it) until "
                                   "it is closed (Esc, Ctrl+Q); --close-at-end closes it and returns. "
                                   "Needs a display: without one it says so (exit 2).")
    p.add_argument("file", metavar="FILE.npz")
    p.add_argument("--speed", type=_positive_float, default=1.0, metavar="X",
                   help="playback speed, 1 = real time (+ and - change it while playing). Default: 1")
    p.add_argument("--close-at-end", action="store_true",
                   help="close the window and return (exit 0) when the playback reaches the end, "
                        "for scripts; without it the window stays open at the end until it is closed")
    p.add_argument("--strain-map", default=None, metavar="FILE",
                   help="a strain map in the partner group's layout, shown (normalised, or combined "
                        "with the map) in place of the reference map")

    p = sub.add_parser("recover", help="assemble a trial cut short (crash, kill) into its .npz",
                       description="Assemble the journals a crash or a kill left behind into session "
                                   "files; a bad journal is named in one line and the others go on.")
    p.add_argument("path", metavar="PATH", help="a journal (*.journal), or a folder searched for them")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="write the session files there (e.g. another disk) instead of beside each "
                        "journal; the journals are then left in place")

    p = sub.add_parser("calibrate", help="calibrate a potentiometer board's rest and full press")
    p.add_argument("port", metavar="serial:PORT|serial:auto", type=_serial_port,
                   help="the board's port, e.g. serial:/dev/ttyACM0, or serial:auto for the one connected")

    p = sub.add_parser("export", help="export a session's samples")
    p.add_argument("file", metavar="PATH", help="a session file (.npz); with --bids also a study folder")
    # what to write: exactly one of these
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--csv", action="store_true", help="write <stem>.csv beside it")
    what.add_argument("--bids", default=None, metavar="DIR",
                      help="write a BIDS 1.10 dataset (motion, beh, events; the maps under "
                           "derivatives/bullet_therapy/) into the new folder DIR; import-bids reads it back")
    what.add_argument("--opensim", action="store_true",
                      help="write the estimated shoulder state as an OpenSim motion, <stem>.mot beside it")
    what.add_argument("--strain-layout", action="store_true",
                      help="write the discomfort map in the partner group's strain-map layout, "
                           "<stem>_strain_layout.npy beside it (48 x 45 x 36 [AR][PE][SE], NaN where "
                           "our grid has no node)")

    p = sub.add_parser("import-bids", help="rebuild session files from a BIDS export",
                       description="Rebuild the session files of a dataset written by `export --bids` "
                                   "(the same arrays and metadata), each at its original relative path.")
    p.add_argument("dir", metavar="DIR", help="the BIDS dataset (the folder with dataset_description.json)")
    p.add_argument("--out", required=True, metavar="D",
                   help="where the session files go (an existing session file is never overwritten)")

    p = sub.add_parser("compare", help="a patient's progress: where discomfort rose or fell",
                       description="Compare session A with B (or a folder's sessions of one participant "
                                   "and task, in time order): the difference map, the cells that rose or "
                                   "fell beyond the noise level, the change in area and peak, a figure.")
    p.add_argument("paths", nargs="+", metavar="A.npz B.npz | DIR",
                   help="two (or more) session files, compared in the order given, or one folder")
    p.add_argument("--participant", default=None, metavar="ID",
                   help="with a folder: the participant whose sessions to compare")
    p.add_argument("--task", default=None, metavar="LABEL",
                   help="with a folder: the task whose sessions to compare")
    p.add_argument("--out", default=None, metavar="DIR",
                   help="where compare.png/.pdf, compare.json and compare.csv go. Default: a folder "
                        "compare_<B's name> beside B")
    return top


def spec_from_args(args):
    """The `TrialSpec` of parsed trial options: the one place a Namespace becomes a trial."""
    from .trial import TrialSpec

    return TrialSpec(task=args.task, side=args.side, participant=args.participant, run=args.run,
                     seed=args.seed, input=args.input, audio=args.audio, t_s=args.t_s,
                     duration_s=args.duration, realtime=args.realtime, pybullet_gui=args.pybullet_gui,
                     pybullet_panels=args.pybullet_panels,
                     # a headless trial draws no 3-D view
                     renderer=args.renderer if args.command == "gui" else "tiny",
                     discomfort_stop=args.discomfort_stop,
                     # in the GUI the operator decides how long a hold may last
                     hold_timeout_s=args.hold_timeout if args.command == "trial" else None,
                     rom=args.rom, out=args.out, operator=args.operator, notes=args.notes,
                     patient=args.patient, gh_offset_mm=args.gh_offset_mm,
                     hold_delay_s=args.hold_delay, hold_gain=args.hold_gain, hold_margin_s=args.hold_margin,
                     calibrate_shoulder=args.calibrate_shoulder,
                     strain_map=_strain_map_checked(args.strain_map))


def _strain_map_checked(path):
    """``--strain-map FILE``: a bad file is one line (exit 2), before any window opens."""
    if path is not None:
        from .strain_map import read_strain_map
        read_strain_map(path)
    return path


def _cmd_gui(args):
    from . import app
    return app.run_gui(spec_from_args(args), autostart=args.autostart)


def _cmd_trial(args):
    from . import app
    if not args.headless:
        raise UsageError("bullet-therapy trial: add --headless (a trial with windows is "
                         "`bullet-therapy gui`)")
    return app.run_trial(spec_from_args(args))


def _cmd_study(args):
    from .study import StudySpec, run_study
    return run_study(StudySpec(participants=args.participants, repetitions=args.repetitions,
                               out=args.out, tasks=args.tasks, seed=args.seed, audio=args.audio,
                               side=args.side, jobs=args.jobs, patients=args.patients,
                               calibrate_shoulder=args.calibrate_shoulder, redo=args.redo))


def _cmd_analyze(args):
    from .analysis import run_analyze
    return run_analyze(args.dir, args.out, fig4=args.fig4, delay_source=args.delay_source,
                       strain_map=_strain_map_checked(args.strain_map))


def _cmd_compare(args):
    from .compare import run_compare
    items = args.paths[0] if len(args.paths) == 1 else args.paths
    return run_compare(items, out=args.out, participant=args.participant, task=args.task)


def _cmd_import_bids(args):
    from .bids import run_import_bids
    return run_import_bids(args.dir, args.out)


def _cmd_export(args):
    if args.bids is not None:
        from .bids import run_export_bids
        return run_export_bids(args.file, args.bids)
    if getattr(args, "opensim", False):
        from .opensim_export import export_opensim
        print(export_opensim(args.file))
        return EXIT_OK
    if getattr(args, "strain_layout", False):
        from .strain_map import export_strain_layout
        return export_strain_layout(args.file)
    from .export import run_export
    return run_export(args.file)


def _cmd_replay(args):

    from .session_file import read_session

    read_session(args.file)               # a bad file is one line, before any window opens
    _strain_map_checked(args.strain_map)
    if not os.environ.get("DISPLAY") and sys.platform.startswith("linux"):
        raise UsageError("bullet-therapy replay: needs a display (DISPLAY is not set); "
                         "`bullet-therapy analyze` makes figures without one")
    from .gui import replay_window

    return replay_window.run(args.file, speed=args.speed, close_at_end=args.close_at_end,
                             strain_map=args.strain_map)


def _cmd_recover(args):
    from .journal import run_recover_command
    return run_recover_command(args.path, out=args.out)


def _cmd_calibrate(args):
    from .potentiometer import run_calibrate_command
    return run_calibrate_command(args.port)


HANDLERS = {
    "gui": _cmd_gui,
    "trial": _cmd_trial,
    "study": _cmd_study,
    "analyze": _cmd_analyze,
    "replay": _cmd_replay,
    "recover": _cmd_recover,
    "calibrate": _cmd_calibrate,
    "export": _cmd_export,
    "compare": _cmd_compare,
    "import-bids": _cmd_import_bids,
}


def main(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    # `bullet-therapy [trial options]` means the GUI, as documented.
    if not argv or (argv[0] not in SUBCOMMANDS and argv[0] not in ("-h", "--help")):
        argv.insert(0, "gui")
    try:
        args = build_parser().parse_args(_join_negative_values(argv))
        return int(HANDLERS[args.command](args) or 0)
    except UsageError as e:
        print(str(e), file=sys.stderr)
        return EXIT_USAGE
    except BadInput as e:
        # Task files, session files, limits: the message already names the thing and field.
        print(f"bullet-therapy: {e}", file=sys.stderr)
        return EXIT_USAGE
    except NotSaved as e:
        print(str(e), file=sys.stderr)
        return EXIT_NOT_SAVED
    except KeyboardInterrupt:
        print("bullet-therapy: interrupted", file=sys.stderr)
        return EXIT_SIGINT
    except Exception:
        traceback.print_exc()
        print("bullet-therapy: internal error (a bug: please report it with the lines above)",
              file=sys.stderr)
        return EXIT_INTERNAL


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
