"""The analysis (rank 5 of the shell): Table I, the figures, the reports, compare, replay.

`analyze.analyze` reads a study folder and runs the parts in order: `sessions` (what the folder
holds), `compensate` (delay- and gain-compensated copies), `results` (per trial), `table`
(Table I), `patients` (simulated patients, reported apart), `report` (``report.md``) and
`figures` (every figure: the one home of matplotlib). `compare` is a patient's progress between
sessions; `replay` a recorded trial played back; `table_trials` which trials Table I counts.
"""
