"""`export PATH --bids DIR` and `import-bids DIR --out D` (issue 15): a study of two real short
trials (and a hand-made session with every kind of event) goes to BIDS, passes the official
validator, and comes back as the same session files; bad datasets are one line, exit 2."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from bullet_therapy.storage import bids_layout
from bullet_therapy.storage.bids_export import BidsError, export_bids, import_bids
from bullet_therapy.storage.session_file import (ARRAY_KEYS, empty_arrays, example_metadata, read_session,
                                         write_session)

from cli_helpers import cli, one_line_exit_2

pytestmark = [pytest.mark.cli]

TINY = {"name": "tiny", "start_deg": [0, 40, 90], "waypoints_deg": [[0, 40, 90], [0, 43, 90]],
        "speed_deg_s": 3.0, "clouds": [{"center_deg": [0, 42, 90], "intensity": 0.8}]}
MOTION = "sub-01/motion/sub-01_task-tiny_tracksys-robot_run-1"


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """Two real trials laid out as a study: sub-01 on a tiny task, sub-02 in free mode."""
    root = tmp_path_factory.mktemp("bids")
    (root / "tiny.json").write_text(json.dumps(TINY))
    src = root / "study"
    for argv in (["--task", str(root / "tiny.json"), "--participant", "01"],
                 ["--task", "free", "--duration", "0.5", "--participant", "02"]):
        r = cli("trial", "--headless", "--audio", "none", *argv, "--out", str(src / f"sub-{argv[3]}"))
        assert r.returncode == 0, r.stderr[-500:]
    r = cli("export", str(src), "--bids", str(root / "ds"))
    assert r.returncode == 0 and r.stderr == "", r.stderr[-500:]
    return root, src, root / "ds"


def assert_same_session(a, b):
    for k in ARRAY_KEYS:
        x, y = a.arrays[k], b.arrays[k]
        assert x.shape == y.shape, k
        assert np.array_equal(np.isnan(x), np.isnan(y)), k
        assert np.allclose(x, y, rtol=1e-15, atol=0, equal_nan=True), k
    assert a.metadata == b.metadata


def test_the_export_is_laid_out_as_bids_motion_and_beh(study):
    _, src, ds = study
    s = read_session(src / "sub-01" / "sub-01_task-tiny_run-1.npz")
    desc = json.loads((ds / "dataset_description.json").read_text())
    assert desc["BIDSVersion"].startswith("1.10") and desc["DatasetType"] == "raw"
    deriv = json.loads((ds / "derivatives/bullet_therapy/dataset_description.json").read_text())
    assert deriv["DatasetType"] == "derivative" and deriv["GeneratedBy"][0]["Name"] == "bullet_therapy"
    assert (ds / "participants.tsv").read_text().split() == ["participant_id", "sub-01", "sub-02"]
    side = json.loads((ds / f"{MOTION}_motion.json").read_text())
    assert side["SamplingFrequency"] == pytest.approx(1 / 0.01) and side["TaskName"] == "tiny"
    channels = [line.split("\t") for line in (ds / f"{MOTION}_channels.tsv").read_text().splitlines()]
    assert channels[0][:5] == ["name", "component", "type", "tracked_point", "units"]
    # a therapy trial has all three states; each angle is a JNTANG channel in degrees
    angles = [c for c in channels[1:] if c[2] == "JNTANG"]
    assert [c[0] for c in angles] == [f"alpha_{w}_{ax}" for w in ("hat", "true", "ref") for ax in ("AR", "PE", "SE")]
    assert {c[4] for c in angles} == {"deg"}
    motion = np.genfromtxt(ds / f"{MOTION}_motion.tsv", delimiter="\t", missing_values="n/a")
    assert motion.shape == (s.n_samples, 10)
    assert np.allclose(motion[:, 1:4], s.alpha_hat_deg)
    # free mode has no reference intensity: the button's table leaves that column out
    free = (ds / "sub-02/beh/sub-02_task-free_run-1_beh.tsv").read_text().splitlines()[0].split("\t")
    assert free[:2] == ["t", "intensity"] and "reference_intensity" not in free
    # every beep is an event of tau_0 = 0.3 s, at the logged onset
    ev_text = (ds / "sub-01/motion/sub-01_task-tiny_run-1_events.tsv").read_text()
    ev = [line.split("\t") for line in ev_text.splitlines()]
    assert ev[0][:3] == ["onset", "duration", "trial_type"]
    beeps = [r for r in ev[1:] if r[2] == "beep"]
    assert len(beeps) == len(s.beep_onsets) > 0
    assert np.allclose([float(r[0]) for r in beeps], s.beep_onsets) and {r[1] for r in beeps} == {"0.3"}
    beh = (ds / "sub-01/beh/sub-01_task-tiny_run-1_beh.tsv").read_text().splitlines()
    assert beh[0].split("\t")[:2] == ["t", "intensity"] and len(beh) == s.n_samples + 1
    m = np.load(ds / f"derivatives/bullet_therapy/{MOTION}_desc-drawn_discomfortmap.npy", allow_pickle=False)
    assert np.array_equal(m, s.map)
    ms = json.loads((ds / f"derivatives/bullet_therapy/{MOTION}_desc-drawn_discomfortmap.json").read_text())
    assert ms["Axes"] == ["AR", "PE", "SE"] and ms["Grid"]["SE"] == list(s.se_deg)
    assert ms["WidthsDeg"] == [60, 25, 25] and ms["SupportThreshold"] == 0.01 and "eqs. 2-4" in ms["Method"]


def _validator():
    try:
        import bids_validator_deno  # noqa: F401
    except ImportError:
        pytest.skip("bids-validator-deno is not installed (pip install bids-validator-deno: the test extra)")
    return [sys.executable, "-c", "import sys; from bids_validator_deno import cli; sys.argv[0] = "
                                  "'bids-validator'; sys.exit(cli())"]


def test_the_official_bids_validator_finds_no_error(study):
    _, _, ds = study
    r = subprocess.run([*_validator(), str(ds), "--format", "json"], capture_output=True, text=True, timeout=300)
    report = json.loads(r.stdout)
    errors = [i for i in report["issues"]["issues"] if i["severity"] == "error"]
    assert errors == [] and r.returncode == 0, errors[:5]
    assert set(report["summary"]["dataTypes"]) >= {"motion", "beh"}
    assert sorted(report["summary"]["subjects"]) == ["01", "02"]


def test_import_bids_rebuilds_the_same_session_files(study, tmp_path):
    _, src, ds = study
    r = cli("import-bids", str(ds), "--out", str(tmp_path / "back"))
    assert r.returncode == 0, r.stderr[-500:]
    originals = sorted(p.relative_to(src) for p in src.rglob("*.npz"))
    assert sorted(p.relative_to(tmp_path / "back") for p in (tmp_path / "back").rglob("*.npz")) == originals
    for rel in originals:
        assert_same_session(read_session(src / rel), read_session(tmp_path / "back" / rel))
    # never over an existing file
    one_line_exit_2(cli("import-bids", str(ds), "--out", str(tmp_path / "back")), "exists")


def test_every_event_kind_and_missing_values_round_trip(tmp_path):
    """A hand-made session: NaN input while faulted, no true state, a patient, every event."""
    ax = (np.arange(-90, 91, 30.0), np.arange(-20, 161, 30.0), np.arange(0, 145, 30.0))
    a = empty_arrays(*ax, n=40)
    rng = np.random.default_rng(3)
    a["t"] = np.arange(40) * 0.02
    a["alpha_hat_deg"] = rng.uniform(0, 90, (40, 3))
    a["alpha_ref_deg"] = rng.uniform(0, 90, (40, 3))
    a["intensity"] = rng.uniform(0, 1, 40)
    a["intensity"][10:15] = np.nan
    a["felt_intensity"] = rng.uniform(0, 1, 40)
    a["true_discomfort_map"] = rng.uniform(0, 1, a["map"].shape)
    a["map"] = rng.uniform(0, 1, a["map"].shape)
    a["beep_onsets"] = np.array([0.0, 1.6 - 1 / 3])
    a["intensity_score"] = np.float64(0.1)
    events = [{"t": 0.2, "kind": "input_fault", "detail": "no data for 0.2 s"},
              {"t": 0.3, "kind": "input_restored", "detail": ""},
              {"t": 0.4, "kind": "pause", "detail": None},
              {"t": 0.5, "kind": "resume", "detail": None},
              {"t": 0.6, "kind": "discomfort_hold", "detail": {"level": 0.9}},
              {"t": 0.7, "kind": "protective_stop", "detail": "Escape\tpressed"}]
    meta = example_metadata(participant="07", task="B", run=3, t_s=0.02, events=events, seed=5,
                            patient={"name": "p"}, notes="line one\nline two")
    src = tmp_path / "src"
    src.mkdir()
    write_session(src / "sub-07_task-B_run-3.npz", a, meta)
    export_bids(src / "sub-07_task-B_run-3.npz", tmp_path / "ds")
    stem = tmp_path / "ds/sub-07/motion/sub-07_task-B"
    rows = [r.split("\t") for r in Path(f"{stem}_run-3_events.tsv").read_text().splitlines()[1:]]
    kinds = {r[2]: r for r in rows}
    assert set(kinds) == {"beep", "input_fault", "input_restored", "pause", "resume", "discomfort_hold",
                          "protective_stop"}
    assert float(kinds["pause"][1]) == pytest.approx(0.1) and float(kinds["input_fault"][1]) == pytest.approx(0.1)
    assert kinds["protective_stop"][3] == "Escape pressed"      # no tab inside a TSV field
    assert "alpha_true" not in Path(f"{stem}_tracksys-robot_run-3_channels.tsv").read_text()
    assert Path(f"{stem}_tracksys-robot_run-3_motion.json").exists()
    assert json.loads(Path(f"{stem}_tracksys-robot_run-3_motion.json").read_text())["SamplingFrequency"] == 50
    back = import_bids(tmp_path / "ds", tmp_path / "back")
    assert [p.name for p in back] == ["sub-07_task-B_run-3.npz"]
    assert_same_session(read_session(src / "sub-07_task-B_run-3.npz"), read_session(back[0]))


def _damaged(study, tmp_path, edit):
    ds = tmp_path / "ds"
    shutil.copytree(study[2], ds)
    edit(ds)
    return ds


def _replace(path, old, new):
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))


def _first_field(path, value):
    text = path.read_text()
    path.write_text(value + text[text.index("\t"):])


def _sidecar(ds, change):
    p = ds / f"{MOTION}_motion.json"
    d = json.loads(p.read_text())
    change(d)
    p.write_text(json.dumps(d))


@pytest.mark.parametrize("edit, words", [
    (lambda ds: (ds / "sub-01/beh/sub-01_task-tiny_run-1_beh.tsv").unlink(), ["beh.tsv", "cannot read"]),
    (lambda ds: (ds / f"derivatives/bullet_therapy/{MOTION}_desc-true_discomfortmap.npy").unlink(),
     ["desc-true_discomfortmap.npy"]),
    (lambda ds: _replace(ds / f"{MOTION}_motion.tsv", "\n", "\tx\n"),
     ["motion.tsv", "line 1", "fields", "channels.tsv"]),
    (lambda ds: _first_field(ds / f"{MOTION}_motion.tsv", "ninety"), ["motion.tsv", "line 1", "column t", "ninety"]),
    (lambda ds: _replace(ds / "sub-01/beh/sub-01_task-tiny_run-1_beh.tsv", "\n0.0\t", "\n0.0\tabc\t"),
     ["beh.tsv", "line 2"]),
    (lambda ds: _replace(ds / f"{MOTION}_channels.tsv", "\tdeg\t", "\trad\t"), ["channels.tsv", "units", "rad"]),
    (lambda ds: _sidecar(ds, lambda d: d.__setitem__("SamplingFrequency", "fast")),
     ["motion.json", "SamplingFrequency"]),
    (lambda ds: _sidecar(ds, lambda d: d["BulletTherapy"]["Metadata"].__setitem__("run", 0)),
     ["motion.json", "metadata.run"]),
    (lambda ds: _sidecar(ds, lambda d: d["BulletTherapy"].__setitem__("SourcePath", "../../evil.npz")),
     ["motion.json", "SourcePath"]),
    (lambda ds: _sidecar(ds, lambda d: d.pop("BulletTherapy")), ["motion.json", "BulletTherapy", "missing"]),
    (lambda ds: (ds / f"{MOTION}_motion.json").write_text('{"TaskName": '), ["motion.json", "JSON"]),
    (lambda ds: _replace(ds / f"derivatives/bullet_therapy/{MOTION}_desc-drawn_discomfortmap.json",
                         '"SE": [', '"SE": [-4.0, '), ["desc-drawn_discomfortmap", "shape"]),
    (lambda ds: (ds / "dataset_description.json").unlink(), ["dataset_description.json"]),
])
def test_bad_datasets_are_one_line_exit_2(study, tmp_path, edit, words):
    ds = _damaged(study, tmp_path, edit)
    one_line_exit_2(cli("import-bids", str(ds), "--out", str(tmp_path / "back")), *words)
    assert not (tmp_path / "back").exists() or not any((tmp_path / "back").rglob("*.npz"))   # all or nothing


def test_bad_targets_and_sources_are_one_line_exit_2(study, tmp_path):
    root, src, ds = study
    one_line_exit_2(cli("export", str(src), "--bids", str(ds)), "--bids", "not an empty folder")
    one_line_exit_2(cli("export", str(tmp_path / "nothing"), "--bids", str(tmp_path / "x")), "nothing", "no such")
    one_line_exit_2(cli("import-bids", str(tmp_path / "nothing"), "--out", str(tmp_path / "x")), "nothing")
    one_line_exit_2(cli("import-bids", str(root), "--out", str(tmp_path / "x")), "dataset_description.json")
    one_line_exit_2(cli("export", str(src), "--csv", "--bids", str(tmp_path / "y")), "--bids", "--csv")


def test_files_beyond_the_limits_are_refused_before_reading(study, tmp_path, monkeypatch):
    monkeypatch.setattr(bids_layout, "MAX_BIDS_TSV_BYTES", 1000)
    with pytest.raises(BidsError, match=r"\.tsv: .*at most 1,000 bytes"):
        import_bids(study[2], tmp_path / "back")
    monkeypatch.undo()
    monkeypatch.setattr(bids_layout, "MAX_BIDS_NPY_BYTES", 1000)
    with pytest.raises(BidsError, match=r"discomfortmap\.npy: .*at most 1,000 bytes"):
        import_bids(study[2], tmp_path / "back")


def test_a_session_without_samples_is_refused_not_written_empty(tmp_path):
    ax = (np.arange(-90, 91, 30.0), np.arange(-20, 161, 30.0), np.arange(0, 145, 30.0))
    a = empty_arrays(*ax, n=0)
    a["t"] = np.zeros(0)
    path = write_session(tmp_path / "sub-01_task-A_run-1.npz", a, example_metadata(participant="01"))
    with pytest.raises(BidsError, match=r"run-1\.npz: t: no samples"):
        export_bids(path, tmp_path / "ds")
    assert not (tmp_path / "ds").exists()


# --------------------------------------------------------------------------- issue 21: nothing on trust

def _rename_session(ds, old, new):
    """Every file of one session renamed (``old`` -> ``new`` in the name), as an adversary would."""
    for p in sorted(ds.rglob(f"*{old}*")):
        p.rename(p.with_name(p.name.replace(old, new)))


def _scale_clock(ds, factor):
    """The clock column (first) of the motion and button tables multiplied by ``factor``."""
    for p, skip in ((ds / f"{MOTION}_motion.tsv", 0), (ds / "sub-01/beh/sub-01_task-tiny_run-1_beh.tsv", 1)):
        lines = p.read_text().splitlines()
        out = lines[:skip] + [repr(float(x.split("\t")[0]) * factor) + x[x.index("\t"):] for x in lines[skip:]]
        p.write_text("\n".join(out) + "\n")


@pytest.mark.parametrize("edit, words", [
    # a file named sub-99 run-7 that holds sub-01 run-1
    (lambda ds: _rename_session(ds, "sub-01_task-tiny", "sub-99_task-tiny"), ["sub-99", "sub-01", "SourcePath"]),
    (lambda ds: _rename_session(ds, "tiny_tracksys-robot_run-1", "tiny_tracksys-robot_run-7"),
     ["motion.json", "run-7", "holds run-1"]),
    (lambda ds: _scale_clock(ds, 1000.0), ["motion.tsv", "column t", "SamplingFrequency", "a clock in ms"]),
    (lambda ds: _sidecar(ds, lambda d: d.pop("SamplingFrequency")), ["motion.json", "SamplingFrequency", "null"]),
    (lambda ds: _sidecar(ds, lambda d: d.__setitem__("SamplingFrequency", 0)), ["SamplingFrequency", "positive"]),
    (lambda ds: _sidecar(ds, lambda d: d.__setitem__("SamplingFrequency", 1000)),
     ["motion.json", "SamplingFrequency", "1000 Hz", "t_s is 0.01"]),
    (lambda ds: _replace(ds / f"{MOTION}_motion.json", '"SamplingFrequency": 100.0',
                         '"SamplingFrequency": ' + "9" * 400), ["motion.json", "SamplingFrequency", "400 digits"]),
    (lambda ds: _replace(ds / f"{MOTION}_motion.json", '"run": 1', '"run": 1e400'),
     ["motion.json", "BulletTherapy.Metadata.run", "too large"]),
])
def test_names_clock_and_numbers_are_checked_against_the_content(study, tmp_path, edit, words):
    ds = _damaged(study, tmp_path, edit)
    one_line_exit_2(cli("import-bids", str(ds), "--out", str(tmp_path / "back")), *words)
    assert not (tmp_path / "back").exists() or not any((tmp_path / "back").rglob("*.npz"))


def test_a_big_motion_table_is_streamed_with_a_progress_bar(study, tmp_path, monkeypatch, capsys):
    from bullet_therapy.storage import bids_import
    from bullet_therapy.storage import tsv_stream

    monkeypatch.setattr(bids_import, "PROGRESS_BYTES", 1)
    monkeypatch.setattr(tsv_stream, "CHUNK_LINES", 16)          # the tiny trial's rows in many chunks
    from bullet_therapy.commands.progress import ProgressBar

    back = import_bids(study[2], tmp_path / "back", progress=ProgressBar)
    assert "import-bids sub-01_task-tiny_tracksys-robot_run-1_motion.tsv" in capsys.readouterr().err
    for p in back:
        assert_same_session(read_session(study[1] / p.relative_to(tmp_path / "back")), read_session(p))


def test_the_readme_order_analyze_into_the_study_then_export(study, tmp_path):
    """The README's tour and docs/commands/export.md: `analyze study --out study/report`, then
    `export study --bids DIR`. The report's compensated copies are analyze's, not recordings:
    left out, said on the line."""
    src = tmp_path / "study"
    shutil.copytree(study[1], src)
    r = cli("analyze", str(src), "--out", str(src / "report"), "--delay-source", "response")
    assert r.returncode == 0, r.stderr[-500:]
    copies = sorted((src / "report").rglob("*.npz"))
    assert copies                                             # there is something to leave out
    r = cli("export", str(src), "--bids", str(tmp_path / "ds"))
    assert r.returncode == 0, r.stderr[-500:]
    word = "copy" if len(copies) == 1 else "copies"
    assert f"BIDS dataset of 2 session(s) ({len(copies)} {word} made by analyze left out)" in r.stdout
    back = import_bids(tmp_path / "ds", tmp_path / "back")
    assert sorted(p.relative_to(tmp_path / "back") for p in back) == \
        sorted(p.relative_to(study[1]) for p in study[1].rglob("*.npz"))


_FULL_DISK = """
import resource, signal, sys
signal.signal(signal.SIGXFSZ, signal.SIG_IGN)        # a write past the limit fails (EFBIG), as on a full disk
resource.setrlimit(resource.RLIMIT_FSIZE, (int(sys.argv[1]), int(sys.argv[1])))
sys.argv = ["bullet-therapy", *sys.argv[2:]]
from bullet_therapy.commands.cli import main
sys.exit(main())
"""


def test_a_full_disk_leaves_nothing_that_looks_complete_and_the_retry_works(study, tmp_path):
    _, src, _ = study
    out = tmp_path / "exports" / "ds"
    # 200 kB: the JSON and TSV files fit, the first map (0.6 MB) does not
    r = subprocess.run([sys.executable, "-c", _FULL_DISK, str(200_000), "export", str(src), "--bids", str(out)],
                       capture_output=True, text=True, timeout=120, cwd=str(Path(__file__).resolve().parents[2]))
    line = one_line_exit_2(r, "discomfortmap.npy", "cannot write")
    assert "nothing was left" in line
    assert not out.exists()
    assert [p.name for p in out.parent.iterdir()] == []         # no partial folder either
    r = cli("export", str(src), "--bids", str(out))
    assert r.returncode == 0, r.stderr[-500:]
    assert len(import_bids(out, tmp_path / "back")) == 2


def test_the_reader_module_imports_on_its_own():
    # bids re-exports bids_import's entry points; bids_import needs only bids_layout
    code = "import bullet_therapy.storage.bids_import as b; print(b.import_bids.__name__)"
    r = subprocess.run([sys.executable, "-c", code],
                       capture_output=True, text=True, cwd=str(Path(__file__).resolve().parents[2]))
    assert r.returncode == 0 and r.stdout.strip() == "import_bids", r.stderr[-500:]


def test_a_source_path_edited_to_match_a_renamed_file_is_refused_too(study, tmp_path):
    """The file named sub-99 run-7 whose SourcePath was edited to say so still holds sub-01
    run-1 (its metadata); and a session file renamed so is refused by the export too."""
    def edit(ds):
        _sidecar(ds, lambda d: d["BulletTherapy"].__setitem__("SourcePath", "sub-01/sub-01_task-tiny_run-7.npz"))
        _rename_session(ds, "tiny_tracksys-robot_run-1", "tiny_tracksys-robot_run-7")
        _rename_session(ds, "sub-01_task-tiny_run-1", "sub-01_task-tiny_run-7")
    ds = _damaged(study, tmp_path, edit)
    one_line_exit_2(cli("import-bids", str(ds), "--out", str(tmp_path / "back")), "motion.json", "run-7",
                    "metadata.run")
    renamed = tmp_path / "src" / "sub-01_task-tiny_run-7.npz"
    renamed.parent.mkdir()
    shutil.copy(study[1] / "sub-01" / "sub-01_task-tiny_run-1.npz", renamed)
    one_line_exit_2(cli("export", str(renamed), "--bids", str(tmp_path / "ds2")), renamed.name, "run-7",
                    "metadata.run")
    assert not (tmp_path / "ds2").exists()
