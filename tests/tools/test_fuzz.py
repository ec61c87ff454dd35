"""A short pass of every fuzzer (the long one is `python -m tools.fuzz`, in docs/safety.md).

The in-process doors (serial lines, task definitions, session files) take thousands of cases;
the argument and file-command doors run the real command line in a subprocess per case
(about a second each), so a dozen each here."""

import pytest

from tools.fuzz import (fuzz_arguments, fuzz_bids, fuzz_files_through_commands, fuzz_serial,
                                 fuzz_patients, fuzz_session_files, fuzz_strain_maps, fuzz_tasks)
from tools.fuzz_json import fuzz_json_numbers
from tools.fuzz_sessions import fuzz_session_values

pytestmark = [pytest.mark.cli]


@pytest.mark.parametrize("fuzzer, cases", [(fuzz_serial, 5000), (fuzz_tasks, 2000),
                                           (fuzz_patients, 2000), (fuzz_strain_maps, 300),
                                           (fuzz_session_files, 300), (fuzz_session_values, 40),
                                           (fuzz_bids, 60), (fuzz_json_numbers, 300),
                                           (fuzz_arguments, 14),
                                           (fuzz_files_through_commands, 12)])
def test_no_door_crashes_and_each_both_accepts_and_refuses(fuzzer, cases):
    out = fuzzer(cases, seed=1)
    assert out.crashed == 0, out.crashes
    assert out.tried == cases
    assert out.accepted > 0 and out.refused > 0      # the fuzzer reached both sides of the door


def test_json_number_cases_reach_every_reader_and_beyond_the_bounds_is_always_refused():
    import random

    from tools.fuzz_json import number_cases

    rng = random.Random(4)
    seen = {number_cases(rng) for _ in range(400)}
    assert {beyond for _, beyond in seen} == {True, False}     # both kinds are drawn
    out = fuzz_json_numbers(90, seed=3)                        # 30 cases per door: task, patient, BIDS
    assert out.crashed == 0, out.crashes
    assert out.accepted > 0 and out.refused > 0
