"""The command line (rank 7, the top of the program): ``bullet-therapy COMMAND``.

`cli` builds the parser and dispatches; one module per command (`app`: ``gui`` and ``trial``;
`study`, `analyze`, `compare`, `export`, `import_bids`, `recover`, `replay`, `calibrate`), and
`trial_options`, the options every trial-running command shares. This package alone parses
arguments (argparse), prints summaries and progress bars (`progress`), and turns errors into
exit statuses (`bullet_therapy.errors`); nothing else imports it.
"""
