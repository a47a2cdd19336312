"""`pickplace run` and `pickplace experiment`: exit codes, messages and records a user sees."""
import json
import subprocess
import sys

import pytest

from pickplace.cli import main


def test_bad_scenario_is_a_clear_error_not_a_traceback(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("objects:\n  - {name: a, model: apple, X_WO: {translation: [0, 0]}, size: 3}\n")
    assert main(["run", str(bad), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and str(bad) in err and "objects[0].size: unknown key" in err


def test_nonpositive_duration_is_rejected(demo_path, capsys):
    assert main(["run", str(demo_path), "--duration", "0", "--quiet"]) == 2
    assert "duration: expected > 0 s, got 0.0" in capsys.readouterr().err


def test_run_prints_real_time_factor(tmp_path):
    scenario = tmp_path / "tiny.yaml"
    scenario.write_text("simulation_duration: 0.1\n"
                        "objects: [{name: a, model: apple, X_WO: {translation: [0.5, 0, 0]}}]\n")
    result = subprocess.run([sys.executable, "-m", "pickplace.cli", "run", str(scenario)],
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr[-1000:]
    assert "simulated 0.10 s in" in result.stdout and "real-time factor" in result.stdout
    assert "sim s" in result.stderr  # the progress bar counts simulated seconds


def test_experiment_wall_time_is_counted_from_the_rows():
    """Two workers' overlapping attempts count once; a kill loses only the unfinished attempt; old rows (no
    finished_at) count in the sum of attempt times only."""
    from pickplace.experiment import wall_time

    rows = [{"finished_at": 100.0, "wall_time": 30.0}, {"finished_at": 110.0, "wall_time": 40.0},  # 70 .. 110
            {"finished_at": 500.0, "wall_time": 20.0},   # after a kill and a resume
            {"wall_time": 12.0}]
    assert wall_time(rows) == {"attempts": 102.0, "elapsed": 60.0, "rows": 4, "rows_timed": 3}
    assert wall_time([]) == {"attempts": 0.0, "elapsed": 0.0, "rows": 0, "rows_timed": 0}


def test_finished_attempts_are_counted_from_the_per_scene_files(tmp_path):
    """After an interrupted run the merged attempts.jsonl is stale; the per-scene files are not."""
    from pickplace.experiment import append_result, finished_attempts

    assert finished_attempts(tmp_path) == 0
    append_result(tmp_path / "attempts.jsonl", {"scene": "scene_01", "target": "a", "attempt": 1})
    for scene, n in (("scene_01", 3), ("scene_02", 2)):
        for i in range(n):
            append_result(tmp_path / "attempts" / f"{scene}.jsonl", {"scene": scene, "target": str(i), "attempt": 1})
    assert finished_attempts(tmp_path) == 5


def test_run_with_targets_reports_each_target(tmp_path, repo, capsys):
    """`pickplace run` on a scenario with targets follows the experiment's protocol (run_scene, tested in
    test_experiment) and says per target what happened; here it resumes rows already there, so nothing moves."""
    from pickplace.cli import main

    rows = [{"scene": "smoke", "target": "tomato_soup_can", "attempt": 1, "success": False, "cause": "missed",
             "poses_after": {"tomato_soup_can": [0.55, 0.1, 0.0, 0, 0, 0], "sugar_box": [0.58, -0.1, 0.0, 0, 0, 90]},
             "wall_time": 3.0},
            {"scene": "smoke", "target": "tomato_soup_can", "attempt": 2, "success": True, "cause": "success",
             "poses_after": {"sugar_box": [0.58, -0.1, 0.0, 0, 0, 90]}, "wall_time": 4.0},
            {"scene": "smoke", "target": "sugar_box", "attempt": 1, "success": False, "cause": "none_feasible",
             "poses_after": {"sugar_box": [0.58, -0.1, 0.0, 0, 0, 90]}, "wall_time": 2.0},
            {"scene": "smoke", "target": "sugar_box", "attempt": 2, "success": False, "cause": "dropped_off_table",
             "poses_after": {}, "wall_time": 2.0}]
    (tmp_path / "attempts.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    assert main(["run", str(repo / "scenarios" / "smoke.yaml"), "--out", str(tmp_path), "--resume"]) == 0
    out = capsys.readouterr().out
    assert "tomato_soup_can: picked in 2 attempts" in out
    assert "sugar_box: not picked in 2 attempts (last: dropped_off_table)" in out
    assert "picked 1 of 2 targets in 4 attempts" in out
    assert main(["run", str(repo / "scenarios" / "smoke.yaml"), "--attempts", "0", "--out", str(tmp_path)]) == 2
    assert "max_attempts: expected >= 1 and <= 10, got 0" in capsys.readouterr().err
