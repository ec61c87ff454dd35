"""Session files (DESIGN.md section 3): round trips, refusals, atomic writes, names."""

import errno
import json
import os
import pickle
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from bullet_therapy.storage import session_file as sf
from bullet_therapy.storage.session_file import (
    ARRAY_KEYS, REQUIRED_METADATA, SCHEMA, SessionFileError, empty_arrays, example_metadata,
    next_run, parse_session_name, read_session, sanitize_label, session_path, write_new_session,
    write_session,
)

ALL_KEYS = {"schema", "metadata", *ARRAY_KEYS}


def make_arrays(n=20, shape=(4, 5, 3), m=4, seed=0):
    rng = np.random.default_rng(seed)
    a = empty_arrays(np.arange(shape[0]) * 4.0 - 8, np.arange(shape[1]) * 4.0,
                     np.arange(shape[2]) * 4.0 + 80, n)
    a["map"] = rng.random(shape)
    a["reference_map"] = rng.random(shape)
    a["t"] = np.arange(n) * 0.01
    for k in ("alpha_hat_deg", "alpha_true_deg", "alpha_ref_deg"):
        a[k] = rng.normal(0, 40, (n, 3))
    a["intensity"] = rng.random(n)
    a["reference_intensity"] = rng.random(n)
    a["beep_onsets"] = np.sort(rng.random(m) * 10)
    a["intensity_score"] = 0.25
    a["map_score"] = np.float64(0.125)
    return a


def members(path):
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def assert_refused(path, key=None):
    with pytest.raises(SessionFileError) as info:
        read_session(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert Path(path).name in msg
    if key is not None:
        assert key in msg and info.value.key == key
    return info.value


@pytest.fixture
def good(tmp_path):
    return write_session(tmp_path / "good.npz", make_arrays(), example_metadata())


# --------------------------------------------------------------------------- round trip

text = st.text(max_size=30)
events = st.lists(st.fixed_dictionaries({
    "t": st.floats(0, 1e4, allow_nan=False),
    "kind": st.sampled_from(["input_fault", "input_restored", "protective_stop", "pause"]),
    "detail": st.one_of(text, st.dictionaries(st.text(max_size=5), st.integers(), max_size=3)),
}), max_size=4)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.integers(0, 40), shape=st.tuples(*[st.integers(1, 6)] * 3), m=st.integers(0, 8),
       seed=st.integers(0, 2**32 - 1), nan_keys=st.sets(st.sampled_from(
           ["alpha_true_deg", "alpha_ref_deg", "intensity", "reference_intensity",
            "intensity_score", "map_score"])),
       participant=text, notes=text, operator=text, ev=events, run=st.integers(1, 10**6),
       seed_meta=st.one_of(st.none(), st.integers(-2**63, 2**63)))
def test_round_trip(n, shape, m, seed, nan_keys, participant, notes, operator, ev, run, seed_meta):
    arrays = make_arrays(n, shape, m, seed)
    for k in nan_keys:
        arrays[k] = np.full(np.shape(arrays[k]), np.nan)
    meta = example_metadata(participant=participant, notes=notes, operator=operator,
                            events=ev, run=run, seed=seed_meta, extra={"ü": [1, 2.5, None]})
    with tempfile.TemporaryDirectory() as d:
        path = write_session(Path(d) / "s.npz", arrays, meta)
        s = read_session(path)
        raw = members(path)  # numpy alone, no pickles
    assert set(raw) == ALL_KEYS
    assert str(raw["schema"]) == SCHEMA
    assert json.loads(str(raw["metadata"])) == meta
    assert s.metadata == meta
    assert set(s.arrays) == set(ARRAY_KEYS)
    for k in ARRAY_KEYS:
        want = np.asarray(arrays[k], dtype=float)
        assert s.arrays[k].shape == want.shape, k
        assert np.array_equal(s.arrays[k], want, equal_nan=True), k
        assert np.array_equal(raw[k], want, equal_nan=True), k
    assert s.t is s.arrays["t"] and s.participant == participant and s.events == ev
    assert s["map"] is s.arrays["map"] and s.n_samples == n


def test_free_mode_defaults(tmp_path):
    a = empty_arrays([0.0, 4.0], [0.0, 4.0, 8.0], [90.0], 5)
    a["t"] = np.arange(5) * 0.01
    s = read_session(write_session(tmp_path / "f.npz", a, example_metadata()))
    assert np.all(s.reference_map == 0) and s.reference_map.shape == (2, 3, 1)
    assert np.all(np.isnan(s.reference_intensity)) and np.isnan(s.map_score)
    assert s.beep_onsets.shape == (0,)


def test_unfilled_time_is_caught_before_writing(tmp_path):
    a = empty_arrays([0.0], [0.0], [0.0], 3)
    with pytest.raises(SessionFileError, match="t: sample times must be finite"):
        write_session(tmp_path / "f.npz", a, example_metadata())
    assert os.listdir(tmp_path) == []


# --------------------------------------------------------------------------- refusals

def test_random_bytes(tmp_path):
    rng = np.random.default_rng(1)
    for i, head in enumerate([b"", b"PK\x03\x04", b"\x93NUMPY", b"\x80\x04"]):
        p = tmp_path / f"junk{i}.npz"
        p.write_bytes(head + rng.bytes(2000))
        assert_refused(p)
    empty = tmp_path / "empty.npz"
    empty.write_bytes(b"")
    assert_refused(empty)


def test_truncated(tmp_path, good):
    data = good.read_bytes()
    for frac in (0.5, 0.9, 0.99):
        p = tmp_path / f"cut{frac}.npz"
        p.write_bytes(data[: int(len(data) * frac)])
        assert_refused(p)


def test_not_there_and_not_an_archive(tmp_path):
    assert_refused(tmp_path / "missing.npz")
    npy = tmp_path / "bare.npz"
    with open(npy, "wb") as f:
        np.save(f, np.zeros(3))
    assert_refused(npy)
    pk = tmp_path / "pickle.npz"
    pk.write_bytes(pickle.dumps({"schema": SCHEMA}))
    assert_refused(pk)
    d = tmp_path / "dir.npz"
    d.mkdir()
    assert_refused(d)


def rewrite(tmp_path, good, name, allow_pickle=False, **changes):
    m = members(good)
    for k, v in changes.items():
        if v is None:
            del m[k]
        else:
            m[k] = v
    p = tmp_path / name
    with open(p, "wb") as f:
        np.savez(f, allow_pickle=allow_pickle, **m)
    return p


@pytest.mark.parametrize("key", sorted(ALL_KEYS))
def test_missing_key(tmp_path, good, key):
    assert_refused(rewrite(tmp_path, good, f"no_{key}.npz", **{key: None}), key)


def test_wrong_schema(tmp_path, good):
    e = assert_refused(rewrite(tmp_path, good, "v3.npz", schema=np.str_("bullet_therapy.session/3")),
                       "schema")
    assert "session/3" in str(e)
    assert_refused(rewrite(tmp_path, good, "v0.npz", schema=np.array([SCHEMA])), "schema")
    assert_refused(rewrite(tmp_path, good, "vb.npz", schema=np.float64(1)), "schema")


@pytest.mark.parametrize("key,bad", [
    ("map", np.zeros((4, 5))),
    ("map", np.zeros((4, 5, 4))),
    ("reference_map", np.zeros((5, 4, 3))),
    ("ar_deg", np.zeros((4, 1))),
    ("pe_deg", np.array([0.0, 4.0, 4.0, 8.0, 12.0])),
    ("t", np.zeros((20, 1))),
    ("t", np.arange(20)[::-1] * 0.01),
    ("alpha_hat_deg", np.zeros((20, 2))),
    ("alpha_true_deg", np.zeros((19, 3))),
    ("alpha_ref_deg", np.zeros(60)),
    ("intensity", np.zeros(21)),
    ("reference_intensity", np.zeros((20, 1))),
    ("beep_onsets", np.zeros((2, 2))),
    ("intensity_score", np.zeros(1)),
    ("map_score", np.zeros((1, 1))),
    ("t", np.array(["a"] * 20)),
    ("intensity", np.zeros(20, dtype=complex)),
    ("intensity", np.zeros(20, dtype=bool)),
])
def test_misshaped_or_wrong_dtype(tmp_path, good, key, bad):
    assert_refused(rewrite(tmp_path, good, f"bad_{key}.npz", **{key: bad}), key)


def test_object_array_inside(tmp_path, good):
    obj = np.empty(20, dtype=object)
    obj[:] = [{"x": 1}] * 20
    p = rewrite(tmp_path, good, "obj.npz", allow_pickle=True, intensity=obj)
    e = assert_refused(p, "intensity")
    assert "pickle" in str(e)
    p = rewrite(tmp_path, good, "objmeta.npz", allow_pickle=True,
                metadata=np.array(json.dumps(example_metadata()), dtype=object))
    assert_refused(p, "metadata")


@pytest.mark.parametrize("text", ['{"participant": ', "[1, 2]", "", '{"a": NaN}', "null"])
def test_metadata_broken(tmp_path, good, text):
    assert_refused(rewrite(tmp_path, good, "meta.npz", metadata=np.str_(text)), "metadata")


@pytest.mark.parametrize("key", REQUIRED_METADATA)
def test_metadata_missing_key(tmp_path, good, key):
    meta = example_metadata()
    del meta[key]
    p = rewrite(tmp_path, good, f"meta_{key}.npz", metadata=np.str_(json.dumps(meta)))
    assert_refused(p, f"metadata.{key}")
    with pytest.raises(SessionFileError, match=f"metadata.{key}: missing"):
        write_session(tmp_path / "w.npz", make_arrays(), meta)
    assert not (tmp_path / "w.npz").exists()


@pytest.mark.parametrize("change,key", [
    ({"events": [{"t": 1.0, "kind": "pause"}]}, "metadata.events[0].detail"),
    ({"events": [{"t": "1", "kind": "pause", "detail": ""}]}, "metadata.events[0].t"),
    ({"events": ["pause"]}, "metadata.events[0]"),
    ({"events": {"t": 1}}, "metadata.events"),
    ({"run": 0}, "metadata.run"),
    ({"side": "both"}, "metadata.side"),
    ({"t_s": -0.01}, "metadata.t_s"),
    ({"widths_deg": [60, 25]}, "metadata.widths_deg"),
    ({"participant": 7}, "metadata.participant"),
    ({"notes": float("nan")}, "metadata.notes"),
    ({"extra": {"x": [1, float("inf")]}}, "metadata.extra.x[1]"),
    ({"extra": object()}, "metadata.extra"),
])
def test_metadata_checked_before_writing(tmp_path, change, key):
    with pytest.raises(SessionFileError) as info:
        write_session(tmp_path / "w.npz", make_arrays(), example_metadata(**change))
    assert info.value.key == key and "w.npz" in str(info.value)
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("change,key", [
    ({"map": np.zeros((3, 3, 3))}, "map"),
    ({"alpha_hat_deg": np.zeros((20, 4))}, "alpha_hat_deg"),
    ({"t": [[0.0, 0.1], [0.2]]}, "t"),
    ({"mapp": np.zeros(3)}, "mapp"),
    ({"schema": SCHEMA}, "schema"),
])
def test_arrays_checked_before_writing(tmp_path, change, key):
    arrays = {**make_arrays(), **change}
    with pytest.raises(SessionFileError) as info:
        write_session(tmp_path / "w.npz", arrays, example_metadata())
    assert info.value.key == key
    assert os.listdir(tmp_path) == []


def test_numpy_scalars_in_metadata_are_plain_json(tmp_path):
    meta = example_metadata(seed=np.int64(3), t_s=np.float32(0.5), extra=(np.bool_(True),))
    s = read_session(write_session(tmp_path / "w.npz", make_arrays(), meta))
    assert s.seed == 3 and s.t_s == 0.5 and s.metadata["extra"] == [True]


# --------------------------------------------------------------------------- atomicity

def test_no_temp_files_left(tmp_path):
    write_session(tmp_path / "a.npz", make_arrays(), example_metadata())
    write_session(tmp_path / "a.npz", make_arrays(seed=2), example_metadata(), overwrite=True)
    assert os.listdir(tmp_path) == ["a.npz"]


def test_failure_while_writing_leaves_nothing(tmp_path, monkeypatch):
    def boom(f, **kw):
        f.write(b"PK\x03\x04 half an archive")
        raise RuntimeError("disk on fire")

    old = write_session(tmp_path / "old.npz", make_arrays(), example_metadata())
    before = old.read_bytes()
    monkeypatch.setattr(np, "savez_compressed", boom)
    with pytest.raises(RuntimeError):
        write_session(tmp_path / "new.npz", make_arrays(), example_metadata())
    with pytest.raises(RuntimeError):
        write_session(old, make_arrays(seed=5), example_metadata(), overwrite=True)
    assert os.listdir(tmp_path) == ["old.npz"]
    assert old.read_bytes() == before


def test_never_overwrites_by_default(tmp_path):
    p = write_session(tmp_path / "a.npz", make_arrays(), example_metadata())
    before = p.read_bytes()
    with pytest.raises(sf.SessionExistsError) as info:
        write_session(p, make_arrays(seed=3), example_metadata())
    assert str(p) in str(info.value)
    assert p.read_bytes() == before and os.listdir(tmp_path) == ["a.npz"]


def test_without_hard_links(tmp_path, monkeypatch):
    def no_link(src, dst):
        raise OSError(errno.EPERM, "Operation not permitted")

    monkeypatch.setattr(os, "link", no_link)
    p = write_session(tmp_path / "a.npz", make_arrays(), example_metadata())
    assert read_session(p).n_samples == 20
    with pytest.raises(sf.SessionExistsError):
        write_session(p, make_arrays(seed=3), example_metadata())
    assert os.listdir(tmp_path) == ["a.npz"]


def test_name_without_suffix(tmp_path):
    p = write_session(tmp_path / "trial", make_arrays(), example_metadata())
    assert p == tmp_path / "trial.npz"
    assert os.listdir(tmp_path) == ["trial.npz"]
    assert read_session(p).n_samples == 20
    assert write_session(str(tmp_path / "x.y"), make_arrays(), example_metadata()).name == "x.y.npz"


# --------------------------------------------------------------------------- naming

def test_labels_are_sanitised():
    assert sanitize_label("P 01-x") == "P01x"
    assert sanitize_label("Zoë") == "Zoe"
    assert sanitize_label("../../etc/passwd") == "etcpasswd"
    assert sanitize_label(7) == "7"
    with pytest.raises(ValueError, match="participant"):
        sanitize_label("--", "participant")
    with pytest.raises(ValueError, match="participant"):
        session_path(".", "日本", "A")


def test_session_path(tmp_path):
    assert session_path(tmp_path, "01", "A", 3) == tmp_path / "sub-01_task-A_run-3.npz"
    assert session_path(tmp_path / "nowhere", "01", "A") == tmp_path / "nowhere" / "sub-01_task-A_run-1.npz"
    assert session_path(tmp_path, "p 1", "my task!", 2).name == "sub-p1_task-mytask_run-2.npz"
    with pytest.raises(ValueError, match="run"):
        session_path(tmp_path, "01", "A", 0)
    assert parse_session_name("sub-01_task-A_run-12.npz") == ("01", "A", 12)
    assert parse_session_name("sub-01_task-A_run-12.wav") == ("01", "A", 12)
    assert parse_session_name("notes.txt") is None


def test_runs_go_up_and_never_overwrite(tmp_path):
    out = tmp_path / "study"
    paths = [write_new_session(out, "01", "A", make_arrays(seed=k), example_metadata()) for k in range(3)]
    assert [p.name for p in paths] == [f"sub-01_task-A_run-{k}.npz" for k in (1, 2, 3)]
    assert [read_session(p).metadata["run"] for p in paths] == [1, 2, 3]
    assert np.array_equal(read_session(paths[0]).map, make_arrays(seed=0)["map"])
    # Other participants and tasks count on their own; any file of a run takes the number.
    assert write_new_session(out, "02", "A", make_arrays(), example_metadata()).name.endswith("run-1.npz")
    (out / "sub-01_task-B_run-4.wav").write_bytes(b"")
    assert next_run(out, "01", "B") == 5
    (out / "sub-01_task-A_run-9.npz").write_bytes(b"")
    assert session_path(out, "01", "A").name == "sub-01_task-A_run-10.npz"
    # An explicit run is used when free, and moved up when taken.
    assert write_new_session(out, "01", "A", make_arrays(), example_metadata(), run=5).name.endswith("run-5.npz")
    p = write_new_session(out, "01", "A", make_arrays(), example_metadata(), run=2)
    assert p.name == "sub-01_task-A_run-10.npz" and read_session(p).run == 10
    assert not [n for n in os.listdir(out) if n.startswith(".")]


def test_a_concurrent_writer_wins_the_name(tmp_path, monkeypatch):
    real = sf._publish_exclusive
    calls = []

    def racing(tmp, final):
        if not calls:
            Path(final).write_bytes(b"the other writer's trial")
        calls.append(final)
        return real(tmp, final)

    monkeypatch.setattr(sf, "_publish_exclusive", racing)
    p = write_new_session(tmp_path, "01", "A", make_arrays(), example_metadata())
    assert p.name == "sub-01_task-A_run-2.npz" and read_session(p).run == 2
    assert (tmp_path / "sub-01_task-A_run-1.npz").read_bytes() == b"the other writer's trial"
    assert sorted(os.listdir(tmp_path)) == ["sub-01_task-A_run-1.npz", "sub-01_task-A_run-2.npz"]


def test_retry_moves_on_even_when_the_scan_sees_nothing(tmp_path, monkeypatch):
    # As on a case-insensitive filesystem: the name is taken but the scan does not match it.
    (tmp_path / "sub-01_task-A_run-1.npz").write_bytes(b"old")
    monkeypatch.setattr(sf, "_taken_runs", lambda *a: [])
    p = write_new_session(tmp_path, "01", "A", make_arrays(), example_metadata())
    assert p.name == "sub-01_task-A_run-2.npz"


def test_error_is_bad_input():
    from bullet_therapy.errors import BadInput
    assert issubclass(SessionFileError, BadInput) and issubclass(SessionFileError, ValueError)
    e = SessionFileError("a/b.npz", "map", "wrong\nshape")
    assert str(e) == "a/b.npz: map: wrong shape" and e.key == "map" and e.path == "a/b.npz"


def test_docstring_examples():
    import doctest
    assert doctest.testmod(sf).failed == 0


def test_schema_1_files_read_with_the_keys_2_added(tmp_path, good):
    """A /1 file (no map_score_layer, true_discomfort_map, felt_intensity; metadata without
    the /2 keys) reads: NaN-filled arrays of the right shapes, null metadata."""
    from bullet_therapy.storage.session_file import ARRAYS_ADDED_IN_2, METADATA_ADDED_IN_2, OLD_SCHEMAS

    m = members(good)
    meta = json.loads(str(m["metadata"]))
    for k in METADATA_ADDED_IN_2:
        del meta[k]
    old = {k: v for k, v in m.items() if k not in ARRAYS_ADDED_IN_2}
    old["schema"] = np.str_(OLD_SCHEMAS[0])
    old["metadata"] = np.str_(json.dumps(meta))
    p = tmp_path / "v1.npz"
    with open(p, "wb") as f:
        np.savez(f, **old)
    s = read_session(p)
    assert s.schema == OLD_SCHEMAS[0]
    assert np.isnan(s.map_score_layer) and s.map_score == 0.125
    assert s.true_discomfort_map.shape == s.map.shape and np.all(np.isnan(s.true_discomfort_map))
    assert s.felt_intensity.shape == s.t.shape and np.all(np.isnan(s.felt_intensity))
    assert all(s.metadata[k] is None for k in METADATA_ADDED_IN_2)
    np.testing.assert_array_equal(s.intensity, m["intensity"])
    # ... and it can be written again, as a /2 file.
    again = read_session(write_session(tmp_path / "v2.npz", s.arrays, s.metadata))
    assert again.schema == SCHEMA and np.isnan(again.map_score_layer)


@pytest.mark.parametrize("key, value", [("gain_compensation", 0), ("gain_compensation", "1"),
                                        ("gh_center_m", [1, 2]), ("gh_offset_mm", "0,0,0"),
                                        ("task_sha256", "abc"), ("patient", [1]),
                                        ("gh_calibration", 3)])
def test_schema_2_metadata_is_checked(tmp_path, key, value):
    with pytest.raises(SessionFileError) as info:
        write_session(tmp_path / "x.npz", make_arrays(), example_metadata(**{key: value}))
    assert info.value.key == f"metadata.{key}"


# --------------------------------------------------------------------------- values readers rely on

def _nan_at(key, index):
    def change(a, meta):
        a[key][index] = np.nan
    return change


def _set(key, index, value):
    def change(a, meta):
        a[key][index] = value
    return change


def _meta(**kw):
    def change(a, meta):
        meta.update(kw)
    return change


def _raw(path, arrays, meta):
    """A file as another program might write it: numpy alone, past the writer's checks."""
    with open(path, "wb") as f:
        np.savez(f, schema=np.str_(SCHEMA), metadata=np.str_(json.dumps(meta)), **arrays)
    return path


@pytest.mark.parametrize("change, key, says", [
    (_set("t", 5, 0.04), "t", "t[5] = 0.04 after t[4] = 0.04"),                 # a repeated time stamp
    (_set("t", 5, 0.035), "t", "strictly increasing"),
    (_nan_at("alpha_hat_deg", (3, 1)), "alpha_hat_deg", "sample 3"),            # one n/a in a TSV
    (_set("alpha_hat_deg", (0, 0), np.inf), "alpha_hat_deg", "sample 0"),
    (_set("intensity", 7, 1.5), "intensity", "intensity[7] (t = 0.07 s) is 1.5"),
    (_set("intensity", 2, -0.1), "intensity", "-0.1"),
    (_set("intensity", 1, np.inf), "intensity", "inf"),                        # only NaN means "none"
    (_set("reference_intensity", 0, 1.2), "reference_intensity", "[0, 1]"),
    (_set("felt_intensity", 4, -0.3), "felt_intensity", "[0, 1]"),
    (_set("map", (1, 2, 0), 1.01), "map", "map[1, 2, 0] is 1.01"),
    (_set("reference_map", (0, 0, 0), -0.5), "reference_map", "[0, 1]"),
    (_set("true_discomfort_map", (3, 4, 2), 2.0), "true_discomfort_map", "[0, 1]"),
    (_set("ar_deg", 1, -8.0), "ar_deg", "strictly increasing"),                  # a grid step of 0
    (_meta(resolution_deg=0), "metadata.resolution_deg", "positive"),
    (_meta(resolution_deg=-4.0), "metadata.resolution_deg", "positive"),
    (_meta(resolution_deg="4"), "metadata.resolution_deg", "positive"),
    (_meta(resolution_deg=3.0), "metadata.resolution_deg", "steps by 4.0"),     # not this grid's step
])
def test_values_a_reader_cannot_use_are_refused_naming_the_file_and_key(tmp_path, change, key, says):
    arrays, meta = make_arrays(), example_metadata()
    change(arrays, meta)
    e = assert_refused(_raw(tmp_path / "sub-01_task-A_run-1.npz", arrays, meta), key)
    assert says in str(e)
    # and the writer never writes one
    with pytest.raises(SessionFileError) as info:
        write_session(tmp_path / "w.npz", arrays, meta)
    assert info.value.key == key and not (tmp_path / "w.npz").exists()


@pytest.mark.parametrize("change", [
    _nan_at("intensity", 3),                                                    # a faulted input
    lambda a, m: (_nan_at("alpha_hat_deg", (3, 1))(a, m), _nan_at("intensity", 3)(a, m)),   # no state, no press
    _set("intensity", 0, 0.0), _set("intensity", 1, 1.0), _set("map", (0, 0, 0), 1.0),
    _set("reference_intensity", 2, 1.0 + 1e-12),                                # rounding, not a level past 1
    _nan_at("map", (0, 0, 0)), _meta(resolution_deg=4.0),
])
def test_the_edges_of_what_a_reader_can_use_still_read(tmp_path, change):
    arrays, meta = make_arrays(), example_metadata()
    change(arrays, meta)
    s = read_session(_raw(tmp_path / "ok.npz", arrays, meta))
    for k in ("t", "intensity", "alpha_hat_deg", "map"):
        np.testing.assert_array_equal(s.arrays[k], arrays[k])
