"""Files (rank 1 of the shell): what a trial, a study or a partner lab reads and writes on disk.

- `session_file`: one trial's ``.npz`` (DESIGN.md section 3): write, read, refuse;
- `atomic`: writes a reader sees whole or not at all;
- `study_lock`: one writer per study folder (``DIR/.lock``, DESIGN.md section 7);
- `csv_export`, `opensim`, `bids_export` / `bids_import` / `bids_layout` / `tsv_stream`,
  `strain_map`: the export formats and the partner group's strain maps.

Imports the core only; nothing here prints (the commands say what these return).
"""
