"""``bullet-therapy export`` (commands/export.py): the writers in storage/ return what they
wrote, the command says it in one line on stdout, exit 0; a broken file is one line, exit 2."""

import numpy as np

from bullet_therapy.commands.cli import main
from bullet_therapy.storage.csv_export import CSV_COLUMNS
from bullet_therapy.storage.session_file import empty_arrays, example_metadata, write_session
from bullet_therapy.storage.strain_map import THEIR_SHAPE, read_strain_map


def _session(tmp_path, n=7):
    a = empty_arrays(np.arange(-90, 91, 4.0), np.arange(-20, 161, 4.0), np.arange(0, 145, 4.0), n=n)
    a["t"] = np.arange(n) * 0.01
    a["alpha_hat_deg"] = np.column_stack([np.zeros(n), np.linspace(10, 40, n), np.full(n, 90.0)])
    a["alpha_true_deg"] = a["alpha_hat_deg"] + 1.0
    a["intensity"] = np.zeros(n)
    return write_session(tmp_path / "sub-sim_task-free_run-1.npz", a, example_metadata())


def test_each_export_says_what_it_wrote_in_one_line(tmp_path, capsys):
    path = _session(tmp_path)
    assert main(["export", str(path), "--csv"]) == 0
    csv = path.with_suffix(".csv")
    assert capsys.readouterr().out == f"{csv}  7 samples x {len(CSV_COLUMNS)} columns\n"
    assert len(csv.read_text().splitlines()) == 8
    assert main(["export", str(path), "--opensim"]) == 0
    mot = path.with_suffix(".mot")
    assert capsys.readouterr().out == f"{mot}\n" and "nRows=7" in mot.read_text()
    assert main(["export", str(path), "--strain-layout"]) == 0
    npy = path.with_name(path.stem + "_strain_layout.npy")
    assert capsys.readouterr().out == (f"{npy}  {THEIR_SHAPE[0]} x {THEIR_SHAPE[1]} x {THEIR_SHAPE[2]} "
                                       "[AR][PE][SE], NaN where our grid has no node\n")
    assert read_strain_map(npy).shape == THEIR_SHAPE
    npy.unlink()
    assert main(["export", str(path), "--bids", str(tmp_path / "ds")]) == 0
    assert capsys.readouterr().out == f"{tmp_path / 'ds'}  BIDS dataset of 1 session(s)\n"
    assert main(["import-bids", str(tmp_path / "ds"), "--out", str(tmp_path / "back")]) == 0
    assert capsys.readouterr().out == f"{tmp_path / 'back'}  1 session file(s) rebuilt from {tmp_path / 'ds'}\n"
    assert (tmp_path / "back" / path.name).exists()


def test_a_broken_file_is_one_line_and_exit_2(tmp_path, capsys):
    bad = tmp_path / "sub-01_task-free_run-1.npz"
    bad.write_bytes(b"not a zip")
    for flag in ("--csv", "--opensim", "--strain-layout"):
        assert main(["export", str(bad), flag]) == 2
        r = capsys.readouterr()
        assert r.out == "" and len(r.err.strip().splitlines()) == 1 and str(bad) in r.err
