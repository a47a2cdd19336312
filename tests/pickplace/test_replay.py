"""Replaying recorded first attempts: the scene states, the pairing, and errors (pickplace.replay)."""
import json

import pytest

from pickplace.replay import compare, first_attempt_states, replay


def _row(scene, target, attempt, cause, poses_after, seed=0):
    return {"scene": scene, "target": target, "attempt": attempt, "success": cause == "success", "cause": cause,
            "poses_after": poses_after, "seed": seed}


def test_first_attempt_states_follow_the_protocol():
    on_table = {"a": [0, 0, 0, 0, 0, 0], "b": [1, 0, 0, 0, 0, 0], "c": [2, 0, 0, 0, 0, 0]}
    rows = [
        _row("s1", "a", 1, "success", {k: v for k, v in on_table.items() if k != "a"}, seed=11),
        _row("s1", "b", 1, "missed", {"b": [1, 0.1, 0, 0, 0, 0], "c": on_table["c"]}, seed=12),
        _row("s1", "b", 2, "none_feasible", {"b": [1, 0.2, 0, 0, 0, 0], "c": [2, 0.05, 0, 0, 0, 0]}, seed=13),
        _row("s1", "c", 1, "success", {}, seed=14),
        _row("s2", "x", 1, "dropped", {"x": [0, 0, 0, 0, 0, 0]}, seed=21),
    ]
    states = first_attempt_states(rows)
    assert [(s["scene"], s["target"], s["seed"], s["recorded"]) for s in states] == [
        ("s1", "a", 11, "success"), ("s1", "b", 12, "missed"), ("s1", "c", 14, "success"), ("s2", "x", 21, "dropped")]
    assert states[0]["poses"] is None and states[3]["poses"] is None  # each scene's first: the scenario's poses
    assert states[1]["poses"] == {"b": on_table["b"], "c": on_table["c"]}  # where a's pick left them
    # b failed twice and was removed; c stays where b's second attempt pushed it.
    assert states[2]["poses"] == {"c": [2, 0.05, 0, 0, 0, 0]}


def test_compare_counts_pairs():
    rows = [{"recorded": "success", "success": True, "cause": "success"},
            {"recorded": "success", "success": False, "cause": "missed"},
            {"recorded": "none_feasible", "success": True, "cause": "success"},
            {"recorded": "missed", "success": False, "cause": "missed"}]
    assert compare(rows) == {"attempts": 4, "recorded_success": 2, "replayed_success": 2, "both": 1,
                             "only_recorded": 1, "only_replayed": 1, "same_cause": 2,
                             "replayed_causes": {"missed": 2}}


def test_replay_errors_name_the_file(tmp_path, repo):
    experiment = repo / "scenarios" / "experiment_smoke.yaml"
    with pytest.raises(FileNotFoundError, match="attempts.jsonl: no recorded attempts"):
        replay(experiment, tmp_path, "antipodal", tmp_path / "out")
    (tmp_path / "attempts.jsonl").write_text(json.dumps(_row("scene_07", "mug", 1, "success", {})) + "\n")
    with pytest.raises(ValueError, match=r"scenes \['scene_07'\] are not in .*experiment_smoke.yaml"):
        replay(experiment, tmp_path, "antipodal", tmp_path / "out")
    (tmp_path / "attempts.jsonl").write_text(json.dumps(_row("smoke", "sugar_box", 1, "success", {}, seed=3)) + "\n")
    with pytest.raises(ValueError, match="smoke/sugar_box was not recorded with the seeds of"):
        replay(experiment, tmp_path, "antipodal", tmp_path / "out")


def test_cli_reports_a_missing_reference(tmp_path, repo, capsys):
    from pickplace.cli import main

    code = main(["replay", str(repo / "scenarios" / "experiment_smoke.yaml"), "--reference", str(tmp_path),
                 "--generator", "antipodal", "--out", str(tmp_path / "out")])
    assert code == 2
    assert f"{tmp_path / 'attempts.jsonl'}: no recorded attempts to replay" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["replay", str(repo / "scenarios" / "experiment_smoke.yaml"), "--generator", "antipodal"])
