"""Numbers in input JSON are bounded before they are converted (issue 21 item 5): a 400-digit
integer in a patient or task file is one line naming the file and the field, exit 2, not an
OverflowError traceback."""

import json

import pytest

from bullet_therapy.json_input import MAX_INT_DIGITS, MAX_MAGNITUDE, NumberOutOfBounds, loads_bounded

from cli_helpers import ROOT, cli, one_line_exit_2

pytestmark = [pytest.mark.cli]


def test_the_bounds_at_their_edges():
    assert MAX_INT_DIGITS == 15 and MAX_MAGNITUDE == 1e15
    ok = loads_bounded('[999999999999999, -999999999999999, 1e15, -1e15, 1e-400, 0.5, 7]')
    assert ok == [999999999999999, -999999999999999, 1e15, -1e15, 0.0, 0.5, 7]
    assert isinstance(ok[0], int) and isinstance(ok[2], float)
    for text, field, words in [
            ('[1, 1000000000000000]', "[1]", "16 digits"),
            ('{"a": {"b": [0, -' + "9" * 400 + ']}}', "a.b[1]", "400 digits"),
            ('{"x": 1.0000001e15}', "x", "beyond"),
            ('{"x": 1e400}', "x", "too large"),
            ('{"x": -1' + "0" * 400 + '.5}', "x", "too large"),
            ('{"x": NaN}', "x", "NaN is not a JSON number"),
            ('{"y": [1, {"z": -Infinity}]}', "y[1].z", "-Infinity"),
            ("9" * 5000, "(top level)", "5,000 digits")]:
        with pytest.raises(NumberOutOfBounds) as e:
            loads_bounded(text)
        assert e.value.field == field and words in e.value.what, (text[:40], e.value)
    # the first bad number in document order is the one named
    with pytest.raises(NumberOutOfBounds, match=r"^a\[0\]: "):
        loads_bounded('{"a": [1e999, NaN], "b": NaN}')
    # what json itself refuses is its own error, as before
    with pytest.raises(json.JSONDecodeError):
        loads_bounded('{"x": 01}')


def _patient(tmp_path, **response):
    d = json.loads((ROOT / "docs" / "example_patient.json").read_text())
    d["response"].update(response)
    p = tmp_path / "patient.json"
    p.write_text(json.dumps(d).replace('"@@"', "9" * 400))
    return p


def test_a_400_digit_integer_in_a_patient_or_task_file_is_one_line(tmp_path):
    p = _patient(tmp_path, gain="@@")
    assert p.stat().st_size < 1000                        # a small, legal JSON file
    one_line_exit_2(cli("trial", "--headless", "--patient", str(p), "--out", str(tmp_path / "o")),
                    str(p), "response.gain", "400 digits")
    task = json.loads((ROOT / "assets" / "tasks" / "A.json").read_text())
    task["clouds"][0]["intensity"] = "@@"
    t = tmp_path / "task.json"
    t.write_text(json.dumps(task).replace('"@@"', "9" * 400))
    one_line_exit_2(cli("trial", "--headless", "--task", str(t), "--out", str(tmp_path / "o")),
                    str(t), "clouds[0].intensity", "400 digits")
    t.write_text(json.dumps({**task, "speed_deg_s": 3}).replace('"speed_deg_s": 3', '"speed_deg_s": 1e400'))
    one_line_exit_2(cli("trial", "--headless", "--task", str(t), "--out", str(tmp_path / "o")),
                    str(t), "speed_deg_s", "too large")
    assert not (tmp_path / "o").exists() or not any((tmp_path / "o").iterdir())
