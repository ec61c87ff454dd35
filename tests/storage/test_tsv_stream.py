"""`tsv_stream.read_numeric_tsv`: the streamed reader gives what the text says, float for float,
across chunk boundaries, and refuses a bad line naming its line and column."""

import numpy as np
import pytest

from bullet_therapy.storage import tsv_stream
from bullet_therapy.errors import BadInput
from bullet_therapy.storage.tsv_stream import read_numeric_tsv


def _read(path, **kw):
    kw.setdefault("header", True)
    return read_numeric_tsv(path, "table", BadInput, 1 << 30, **kw)


def test_numbers_and_na_read_back_exactly_across_chunks(tmp_path, monkeypatch):
    monkeypatch.setattr(tsv_stream, "CHUNK_LINES", 7)          # many chunks, one short at the end
    rng = np.random.default_rng(2)
    a = rng.standard_normal((100, 3)) * 10.0 ** rng.integers(-300, 300, (100, 3))
    a[5, 1] = np.nan
    a[9, 2] = np.inf
    text = "x\ty\tz\n" + "".join("\t".join("n/a" if v != v else repr(float(v)) for v in row) + "\n" for row in a)
    p = tmp_path / "t.tsv"
    p.write_text(text)
    head, got = _read(p)
    assert head == ["x", "y", "z"]
    assert np.array_equal(got, a, equal_nan=True)            # the very floats: repr reads back exactly
    # no newline at the end, and CRLF lines: the same rows
    p.write_text(text.rstrip("\n"))
    assert np.array_equal(_read(p)[1], a, equal_nan=True)
    p.write_bytes(text.replace("\n", "\r\n").encode())
    assert np.array_equal(_read(p)[1], a, equal_nan=True)


@pytest.mark.parametrize("body, words", [
    ("1\t2\n3\n", ["line 3", "1 fields, expected 2"]),
    ("1\t2\n\n3\t4\n", ["line 3", "1 fields"]),                   # a blank line is not skipped
    ("1\tnan\n", ["line 2 column b", "'nan'"]),                   # BIDS's missing value is n/a
    ("1\t0x10\n", ["line 2 column b", "0x10"]),
    ("1\t1_0\n", ["line 2 column b"]),
    ("1\t\uff19\n", ["line 2 column b"]),                          # a full-width digit
    ("1\t 2\n", ["line 2 column b"]),
    ("", ["(header)", "empty"]),
])
def test_a_bad_line_is_named(tmp_path, body, words):
    p = tmp_path / "t.tsv"
    p.write_text(("a\tb\n" if body else "") + body)
    with pytest.raises(BadInput) as e:
        _read(p)
    assert str(e.value).startswith(f"{p}: ") and "\n" not in str(e.value)
    for w in words:
        assert w in str(e.value)


def test_limits_and_the_progress_bar(tmp_path, capsys):
    p = tmp_path / "t.tsv"
    p.write_text("t\n" + "".join(f"{i * 0.01!r}\n" for i in range(5000)))
    with pytest.raises(BadInput, match="at most 100 bytes"):
        read_numeric_tsv(p, "table", BadInput, 100)
    with pytest.raises(BadInput, match="is a folder"):
        _read(tmp_path)
    from bullet_therapy.commands.progress import ProgressBar

    _, got = read_numeric_tsv(p, "table", BadInput, 1 << 30, progress_bytes=1, progress_label="reading t",
                              progress=ProgressBar)
    assert np.array_equal(got[:, 0], np.arange(5000) * 0.01)
    err = capsys.readouterr().err
    assert "reading t" in err and "100%" in err
