"""Property tests of malformed input (issue 22): hypothesis drives the mutations of ``fuzzing.py`` (``make
fuzz`` runs thousands more and writes the counts to BENCHMARKS.md)."""

import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import fuzzing

FAST = settings(max_examples=30, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)


@pytest.fixture(scope="module")
def folder():
    with tempfile.TemporaryDirectory(dir=fuzzing.SCENARIOS, prefix=".fuzz-") as tmp:
        yield Path(tmp)


@FAST
@given(rng=st.randoms(use_true_random=False))
def test_malformed_scenarios_are_refused_in_one_line_and_valid_ones_load(rng):
    with tempfile.TemporaryDirectory(dir=fuzzing.SCENARIOS, prefix=".fuzz-") as tmp:
        case = fuzzing.scenario_case(rng)
        assert fuzzing.run_file_case(case, Path(tmp)) == ("ok", ""), case.text[:2000]


@FAST
@given(rng=st.randoms(use_true_random=False))
def test_malformed_experiments_are_refused_in_one_line_and_valid_ones_load(rng):
    with tempfile.TemporaryDirectory(dir=fuzzing.SCENARIOS, prefix=".fuzz-") as tmp:
        case = fuzzing.experiment_case(rng)
        assert fuzzing.run_file_case(case, Path(tmp)) == ("ok", ""), case.text


@pytest.fixture(scope="module")
def generators():
    from grasping.antipodal import AntipodalGenerator
    from grasping.contact_graspnet.inference import ContactGraspNetGenerator

    return [AntipodalGenerator(), ContactGraspNetGenerator.from_checkpoint(forward_passes=1)]


@settings(max_examples=15, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
@given(rng=st.randoms(use_true_random=False), which=st.integers(0, 1))
def test_malformed_predict_calls_name_the_argument_and_valid_ones_give_sane_grasps(generators, rng, which):
    case = fuzzing.predict_case(rng, n=800)
    assert fuzzing.run_predict_case(case, generators[which]) == ("ok", ""), case.what


def test_the_oracle_can_fail(folder):
    """The checks the harness makes do catch what they look for."""
    accepted = fuzzing.Case("scenario", False, "simulation_duration", (fuzzing.SCENARIOS / "smoke.yaml").read_text())
    assert fuzzing.run_file_case(accepted, folder)[0] == "accepted_invalid"
    refused = fuzzing.Case("scenario", True, "", "simulation_duration: -1\n")
    assert fuzzing.run_file_case(refused, folder)[0] == "refused_valid"
    unnamed = fuzzing.Case("scenario", False, "random_seed", "simulation_duration: -1\n")
    assert fuzzing.run_file_case(unnamed, folder)[0] == "unnamed"
    from grasping.antipodal import AntipodalGenerator
    from grasping.synthetic import table_top_cloud

    garbage = fuzzing.Case("predict", True, "empty", call={"points_C": table_top_cloud(3000).points_C})
    assert fuzzing.run_predict_case(garbage, AntipodalGenerator())[0] == "garbage"  # grasps for a "degenerate" cloud
