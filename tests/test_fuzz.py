"""A short pass of every fuzzer (the long one is `python -m bullet_therapy.fuzz`, in the README)."""

import pytest

from bullet_therapy.fuzz import fuzz_arguments, fuzz_serial, fuzz_session_files, fuzz_tasks


@pytest.mark.parametrize("fuzzer, cases", [(fuzz_serial, 5000), (fuzz_tasks, 2000),
                                           (fuzz_session_files, 300), (fuzz_arguments, 300)])
def test_no_door_crashes_and_each_both_accepts_and_refuses(fuzzer, cases):
    out = fuzzer(cases, seed=1)
    assert out.crashed == 0, out.crashes
    assert out.tried == cases
    assert out.accepted > 0 and out.refused > 0      # the fuzzer reached both sides of the door
