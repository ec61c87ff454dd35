"""One trial (rank 3 of the shell): its spec, its lifecycle, its loop, its journal.

- `spec`: `TrialSpec`, the one description of a trial, and the loop's `SessionConfig` derived
  from it (`session_config`);
- `trial`: `Trial`, the one lifecycle (open, begin, tick / run, interrupt, save, close) for the
  headless trial, the study's workers and the GUI;
- `loop`: `TrialLoop`, one sample at a time (the world, the input, the map, the beeps, safety);
- `pacing`: what paces the samples (as fast as they go, the wall clock, Tk's ``after()``) and
  the real-time-factor watch; `silent_start`: the stop for an input silent from the start;
  `signals`: Ctrl+C / SIGTERM to the lifecycle's interrupt, and their exit statuses;
  `summary`: the one line a saved trial is reported by; `journal`: the crash-safe record and
  its recovery.
"""
