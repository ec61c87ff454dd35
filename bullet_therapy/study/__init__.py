"""A simulated study (rank 4 of the shell, paper Sec. III-D): ``bullet-therapy study``.

- `spec`: `StudySpec` (checked when built) and `PlannedTrial` (one planned trial; also the GUI
  protocol's step);
- `plan`: every trial in running order, with its file name and seed;
- `resume`: what a folder already holds, what a resume may not change, which trials run;
- `run`: `run_study`, returning a `StudyResult`; `workers`: the trials in this process or in
  ``--jobs`` processes (`StudyJob`); `manifest`: ``study.json`` and ``study.jsonl``.
"""
