"""A fast, seeded slice of the fuzzer (tests/fuzzing.py): hostile overrides and broken files never crash."""

from __future__ import annotations

import random

import pytest

import fuzzing

SEED = 20261215


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    return tmp_path_factory.mktemp("fuzz")


def test_hostile_plan_overrides_end_in_one_line_or_a_certified_plan(workdir):
    cases = fuzzing.plan_cases(random.Random(SEED), 16, workdir, ["fixed_schedule", "scip"])
    outcomes = [fuzzing.run_in_process(case) for case in cases]
    bad = [(o.case.name, o.why) for o in outcomes if not o.ok]
    assert not bad, bad
    assert sum(o.exit_code == 2 for o in outcomes) >= len(cases) // 2  # most hostile values are rejected


def test_every_impossible_combination_is_rejected(workdir):
    for overrides in fuzzing.IMPOSSIBLE:
        argv = ["plan", str(fuzzing.TINY), "--out", str(workdir / "impossible")]
        for item in overrides:
            argv += ["--set", item]
        outcome = fuzzing.run_in_process(fuzzing.Case(" ".join(overrides), tuple(argv)))
        assert outcome.ok and outcome.exit_code == 2, (overrides, outcome.why)


def test_broken_input_files_end_in_one_line_or_a_report(workdir):
    cases = [c for c in fuzzing.file_cases(random.Random(SEED), workdir) if not c.name.startswith("train/bad_demos")]
    outcomes = [fuzzing.run_in_process(case) for case in cases]
    bad = [(o.case.name, o.why) for o in outcomes if not o.ok]
    assert not bad, bad
    verdicts = {o.case.name: o.exit_code for o in outcomes}
    assert verdicts["verify/nan_entry"] == 1 and verdicts["verify/half_contact"] == 1  # reported, not accepted
    assert verdicts["verify/truncated"] == 2 and verdicts["evaluate/not_a_zip"] == 2
