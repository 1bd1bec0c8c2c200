"""The numbers of tests/battery.py, bit for bit: every solver, `simulate`, the six FMUs and their
variable tables give exactly what tests/data/battery.json recorded.

The exact-solution tests say the numbers are right; this guard says a change of structure did not
move them. When a change of numbers is intended, re-record the file (and say so in the commit):
``OPENBLAS_NUM_THREADS=1 python tests/battery.py write DIR`` with DIR the FMUs of
``python build_fmu.py --dest DIR --no-cross``.
"""
from __future__ import annotations

import json

import battery
import pytest
from threadpoolctl import threadpool_limits


@pytest.fixture(scope="module")
def recorded() -> dict:
    return json.loads(battery.DATA.read_text())


def assert_bit_identical(got: dict, want: dict) -> None:
    got = json.loads(json.dumps(got))          # the recorded form: tuples as lists
    diff = battery.differences(got, want)
    assert not diff, (f"{len(diff)} of {len(want)} battery runs differ from {battery.DATA.name}: {', '.join(diff)}. "
                      "If the change of numbers is intended, re-record them with "
                      "`OPENBLAS_NUM_THREADS=1 python tests/battery.py write DIR` (DIR: the FMUs of "
                      "`python build_fmu.py --dest DIR --no-cross`)")


def test_library_runs_are_bit_identical(recorded):
    want = {k: v for k, v in recorded.items() if ":" not in k}
    assert len(want) == len(battery.LIBRARY_CASES) + 1          # the steppers and one simulate run
    with threadpool_limits(1, user_api="blas"):                 # as recorded
        got = battery.library_runs()
    assert_bit_identical(got, want)


def test_fmu_runs_and_variable_tables_are_bit_identical(recorded, fmu_dir):
    want = {k: v for k, v in recorded.items() if ":" in k}
    assert {k.split(":")[0] for k in want} == set(battery.GEAR_FMUS + battery.MACHINE_FMUS)
    with threadpool_limits(1, user_api="blas"):
        got = battery.fmu_runs(fmu_dir)
    assert_bit_identical(got, want)
