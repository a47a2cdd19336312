"""The experiment pipeline on the smoke scene (1 scene, 2 targets) with the antipodal baseline."""
import json

import numpy as np
import pytest

from pickplace.experiment import (
    code_version,
    initial_poses,
    load_experiment,
    read_results,
    run_attempt,
    run_experiment,
    summarize,
    tried_grasps,
)
from pickplace.report import code_versions, filter_rejections, write_report
from pickplace.feasibility import repeats_of
from pickplace.scenario import FilterConfig, ScenarioError, load_scenario
from pickplace.sequencer import make_grasp_generator

CAUSES = {"success", "no_grasp_on_target", "none_feasible", "planning_failed", "missed", "dropped", "dropped_off_table",
          "knocked_object_off_table", "target_not_visible", "target_moved_before_perception", "timeout"}


@pytest.fixture(scope="module")
def smoke_run(repo, tmp_path_factory):
    out = tmp_path_factory.mktemp("results") / "antipodal"
    record_dir = out.parent / "recordings"
    record_dir.mkdir()
    rows = run_experiment(repo / "scenarios" / "experiment_smoke.yaml", "antipodal", out, executor="serial",
                          record_dir=record_dir)
    return out, rows


def test_protocol_and_results_file(smoke_run):
    out, rows = smoke_run
    lines = (out / "attempts.jsonl").read_text().splitlines()
    assert [json.loads(x) for x in lines] == rows

    def strict(constant):  # NaN, Infinity: not JSON, refused by strict parsers
        raise ValueError(f"not JSON: {constant}")

    assert [json.loads(x, parse_constant=strict) for x in lines] == rows
    targets = ["tomato_soup_can", "sugar_box"]
    assert {r["target"] for r in rows} == set(targets)
    for target in targets:
        tries = [r for r in rows if r["target"] == target]
        assert 1 <= len(tries) <= 2
        assert [r["attempt"] for r in tries] == list(range(1, len(tries) + 1))
        assert all(not r["success"] for r in tries[:-1])  # a success ends the target's attempts
        assert all(r["cause"] in CAUSES for r in tries)
    for r in rows:
        assert r["success"] == (r["cause"] == "success")
        assert r["target"] not in r["poses_after"] or not r["success"]  # a picked object left the table
        assert r["record"]["timings"]["perceive"] > 0


def test_scene_playback_is_recorded(smoke_run):
    out, rows = smoke_run
    html = (out.parent / "recordings" / "smoke.html").read_text()
    assert len(html) > 1_000_000 and "<html" in html


def test_first_target_is_picked(smoke_run):
    """The soup can stands alone, seen well: the baseline picks it on the first attempt."""
    _, rows = smoke_run
    first = rows[0]
    assert first["target"] == "tomato_soup_can" and first["attempt"] == 1
    assert first["success"], first["cause"]
    assert first["record"]["hand_width_after_lift"] == pytest.approx(0.067, abs=0.008)  # the can's diameter


def test_resume_adds_nothing(smoke_run, repo):
    out, rows = smoke_run
    again = run_experiment(repo / "scenarios" / "experiment_smoke.yaml", "antipodal", out, executor="serial")
    assert again == rows
    assert len((out / "attempts.jsonl").read_text().splitlines()) == len(rows)


def test_a_results_folder_holds_one_experiment_seed(smoke_run, repo, tmp_path):
    import shutil

    out, rows = smoke_run
    copy = tmp_path / "antipodal"
    shutil.copytree(out, copy)
    experiment = repo / "scenarios" / "experiment_smoke.yaml"
    base = load_experiment(experiment)[0].seed
    assert run_experiment(experiment, "antipodal", copy, executor="serial", seed=base) == rows
    with pytest.raises(ValueError, match=f"another experiment seed than {base + 1}.*use another results folder"):
        run_experiment(experiment, "antipodal", copy, executor="serial", seed=base + 1)
    with pytest.raises(ScenarioError, match="--seed.*seed.*-1"):
        run_experiment(experiment, "antipodal", tmp_path / "new", executor="serial", seed=-1)
    assert read_results(copy / "attempts.jsonl") == rows


def test_summary_and_report(smoke_run, repo):
    out, rows = smoke_run
    summary = summarize(rows, {"smoke": ["tomato_soup_can", "sugar_box"]})
    total = summary["total"]
    assert total["targets"] == 2 and total["attempts"] == len(rows)
    assert total["success"] == sum(r["success"] for r in rows)
    assert total["success_rate"] == pytest.approx(total["success"] / 2)
    assert total["first_attempt"] <= total["success"]
    assert sum(total["failure_causes"].values()) == len(rows) - total["success"]
    assert total["displacing_attempts"] == sum(bool(r["displaced"]) for r in rows) <= len(rows)
    report = write_report(out.parent, {"antipodal": summary}, {"antipodal": rows})
    text = report.read_text()
    assert "| antipodal (this run) |" in text and "90.20 %" in text
    assert f"more than 2 cm (whatever their outcome): antipodal {total['displacing_attempts']} of {len(rows)}." in text
    for png in ("success_per_scene.png", "stage_times.png"):
        assert (out.parent / png).stat().st_size > 5000


def test_report_says_what_rejected_the_grasps_of_none_feasible_attempts(smoke_run, tmp_path):
    _, rows = smoke_run
    reasons = [{"hand_collides_with_cloud": 30, "hand_collides_with_target": 10},
               {"hand_collides_with_cloud": 50, "ik_failed_lift": 10}]
    stuck = [dict(rows[0], cause="none_feasible", success=False, record=dict(rows[0]["record"], reasons=r))
             for r in reasons]
    others = [r for r in rows if r["cause"] != "none_feasible"]
    assert filter_rejections(stuck + others) == {"hand_collides_with_cloud": 80, "hand_collides_with_target": 10,
                                                 "ik_failed_lift": 10}
    summary = summarize(stuck, {"smoke": ["tomato_soup_can", "sugar_box"]})
    text = write_report(tmp_path, {"antipodal": summary}, {"antipodal": stuck}).read_text()
    assert ("antipodal, what rejected the grasps of its `none_feasible` attempts: hand_collides_with_cloud 80 %, "
            "hand_collides_with_target 10 %, ik_failed_lift 10 % (of 100)") in text


def test_same_seed_same_outcome(smoke_run, repo):
    """Rerunning the scene's first attempt (same poses, same seed) gives the same outcome."""
    _, rows = smoke_run
    first = rows[0]
    scenario = load_scenario(repo / "scenarios" / "smoke.yaml")
    generator = make_grasp_generator(scenario.grasp_generator, "antipodal")
    again = run_attempt(scenario, "smoke", initial_poses(scenario), first["target"], 1, generator, seed=first["seed"],
                        max_time=40.0).to_json()
    assert again["cause"] == first["cause"]
    np.testing.assert_allclose(again["record"]["grasp"]["X_WG"], first["record"]["grasp"]["X_WG"], atol=1e-4)
    assert again["poses_after"].keys() == first["poses_after"].keys()
    for name in first["poses_after"]:
        np.testing.assert_allclose(again["poses_after"][name], first["poses_after"][name], atol=1e-4)


def test_an_attempt_does_not_execute_a_lost_grasp_again(smoke_run, repo):
    """The first attempt's scene again, told that its executed grasp was lost: that grasp is `tried_before`
    and another one is executed."""
    _, rows = smoke_run
    first = rows[0]
    scenario = load_scenario(repo / "scenarios" / "smoke.yaml")
    generator = make_grasp_generator(scenario.grasp_generator, "antipodal")
    lost = np.asarray(first["record"]["grasp"]["X_WG"])[None]
    again = run_attempt(scenario, "smoke", initial_poses(scenario), first["target"], 2, generator, seed=first["seed"],
                        max_time=40.0, tried_X_WG=lost).to_json()
    assert again["record"]["reasons"].get("tried_before", 0) >= 1
    if again["record"]["grasp"]:
        config = FilterConfig()
        assert not repeats_of(np.asarray(again["record"]["grasp"]["X_WG"])[None], lost, config.tried_distance,
                              config.tried_angle)[0]


def test_tried_grasps_are_the_lost_executed_ones():
    X = np.eye(4).tolist()
    rows = [{"target": "a", "success": False, "record": {"grasp": {"X_WG": X}}},
            {"target": "a", "success": False, "record": {"grasp": {}}},        # stopped before executing
            {"target": "b", "success": False, "record": {"grasp": {"X_WG": X}}},
            {"target": "a", "success": True, "record": {"grasp": {"X_WG": X}}}]
    assert tried_grasps(rows, "a").shape == (1, 4, 4)
    assert tried_grasps(rows, "c").shape == (0, 4, 4)


def test_ray_executor_runs_the_protocol(tmp_path, repo):
    """The same protocol through Ray tasks (a local Ray instance): a target outside the camera's view
    is reported as not visible, twice (two attempts), without simulating a motion."""
    pytest.importorskip("ray")
    scene = (repo / "scenarios" / "smoke.yaml").read_text()
    scene = scene.replace("[0.55, 0.10, 0.0005]", "[1.00, 0.72, 0.0005]").replace(
        "targets: [tomato_soup_can, sugar_box]", "targets: [tomato_soup_can]")
    (tmp_path / "hidden.yaml").write_text(scene)
    (tmp_path / "experiment.yaml").write_text("scenes: [hidden.yaml]\nmax_attempts: 2\nseed: 1\n")
    rows = run_experiment(tmp_path / "experiment.yaml", "antipodal", tmp_path / "out", workers=1, executor="ray")
    assert [(r["target"], r["attempt"], r["cause"]) for r in rows] == \
        [("tomato_soup_can", 1, "target_not_visible"), ("tomato_soup_can", 2, "target_not_visible")]
    assert read_results(tmp_path / "out" / "attempts.jsonl") == rows


def test_bad_experiment_file(tmp_path):
    path = tmp_path / "e.yaml"
    path.write_text("scenes: [nope.yaml]\n")
    with pytest.raises(ScenarioError, match=r"scenes\[0\]: file not found"):
        load_experiment(path)
    path.write_text("scenes: [nope.yaml]\nmax_attempt: 2\n")
    with pytest.raises(ScenarioError, match=r"max_attempt: unknown key \(did you mean 'max_attempts'"):
        load_experiment(path)
    assert read_results(tmp_path / "missing.jsonl") == []


@pytest.mark.parametrize("text, expected", [
    ("scenes: [s.yaml]\nmax_attempt_time: -1\n", "max_attempt_time: expected > 0 and <= 3600 s, got -1"),
    ("scenes: [s.yaml]\nmax_attempt_time: 0\n", "max_attempt_time: expected > 0 and <= 3600 s, got 0"),
    ("scenes: [s.yaml]\nmax_attempt_time: .nan\n", "max_attempt_time: expected a finite number, got nan"),
    ("scenes: [s.yaml]\nmax_attempts: 1000000000\n", "max_attempts: expected >= 1 and <= 10, got 1000000000"),
    ("scenes: [s.yaml]\nseed: -1\n", "seed: expected >= 0 and <= 4294967295, got -1"),
    ("scenes: []\n", "scenes: expected at least one scenario file, got an empty list"),
    ("scenes: [s.yaml, ./s.yaml]\n", "scenes[1]: './s.yaml' is scenes[0] again; list each scene once"),
])
def test_experiment_limits_are_checked(tmp_path, text, expected):
    (tmp_path / "s.yaml").write_text("targets: []\n")
    path = tmp_path / "e.yaml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as err:
        load_experiment(path)
    msg = str(err.value)
    assert msg.startswith(str(path)) and expected in msg and "\n" not in msg, msg


def test_attempts_record_the_code_version(smoke_run, tmp_path):
    _, rows = smoke_run
    version = code_version()
    assert version == "" or len(version.split("-")[0]) >= 7  # a short git hash, "-dirty" when modified
    assert {r["commit"] for r in rows} == {version}
    assert code_versions({"antipodal": rows, "contact_graspnet": rows}) == {
        "antipodal": [version or "unrecorded"], "contact_graspnet": [version or "unrecorded"]}
    mixed_rows = {"antipodal": rows, "contact_graspnet": [{**rows[0], "commit": "abc1234"}]}
    assert code_versions(mixed_rows) == {"antipodal": [version or "unrecorded"], "contact_graspnet": ["abc1234"]}
    summary = {"antipodal": summarize(rows, {"smoke": ["tomato_soup_can", "sugar_box"]})}
    summary["contact_graspnet"] = summarize(mixed_rows["contact_graspnet"], {"smoke": ["tomato_soup_can", "sugar_box"]})
    report = write_report(tmp_path, summary, mixed_rows).read_text()
    assert "more than one code version" in report and "abc1234" in report
    single = write_report(tmp_path, {"antipodal": summary["antipodal"]}, {"antipodal": rows}).read_text()
    assert f"Code commit `{version or 'unrecorded'}` for every attempt" in single


def test_replay_of_the_recorded_run_reproduces_it(smoke_run, repo, tmp_path):
    """The same generator and code replayed on the recorded first attempts: the same outcome on each."""
    from pickplace.replay import replay

    out, rows = smoke_run
    experiment = repo / "scenarios" / "experiment_smoke.yaml"
    replayed = replay(experiment, out, "antipodal", tmp_path / "replay", executor="serial")
    firsts = [r for r in rows if r["attempt"] == 1]
    assert [(r["target"], r["cause"]) for r in replayed] == [(r["target"], r["cause"]) for r in firsts]
    assert all(r["recorded"] == r["cause"] for r in replayed)
    summary = json.loads((tmp_path / "replay" / "summary.json").read_text())
    assert summary["same_cause"] == len(firsts) and summary["only_recorded"] == summary["only_replayed"] == 0
    assert replay(experiment, out, "antipodal", tmp_path / "replay", executor="serial") == replayed  # resumes


def test_rows_are_strict_json():
    from pickplace.experiment import json_line

    line = json_line({"a": float("nan"), "b": [1.0, float("inf")], "c": {"d": -float("inf")}, "e": 2})
    assert line.endswith("\n") and "NaN" not in line and "Infinity" not in line
    assert json.loads(line) == {"a": None, "b": [1.0, None], "c": {"d": None}, "e": 2}


def test_a_torn_last_line_is_dropped_on_resume(tmp_path):
    from pickplace.experiment import drop_torn_tail, json_line, read_results

    path = tmp_path / "scene.jsonl"
    path.write_text(json_line({"attempt": 1}) + '{"attempt": 2, "targ')  # killed in the middle of an append
    assert drop_torn_tail(path) and read_results(path) == [{"attempt": 1}]
    assert not drop_torn_tail(path)  # nothing more to drop
    path.write_text(json_line({"attempt": 1}) + '{"attempt": 2}')  # complete, only the newline missing
    assert not drop_torn_tail(path) and len(read_results(path)) == 2
    path.write_text('{"broken\n' + json_line({"attempt": 2}))  # a broken line inside is still an error
    assert not drop_torn_tail(path)
    with pytest.raises(ValueError, match="scene.jsonl:1: not a JSON line"):
        read_results(path)


@pytest.mark.parametrize("args, cause", [
    ((False, "executed", True, False, [], 0.0, 0.05), "timeout"),
    ((True, "executed", True, False, ["b"], 0.0, 0.05), "knocked_object_off_table"),
    ((True, "executed", True, False, [], 0.3, 0.05), "success"),
    ((True, "target_not_visible", False, False, [], 0.05, 0.0), "target_moved_before_perception"),
    ((True, "target_not_visible", False, False, [], 0.0, 0.0), "target_not_visible"),
    ((True, "executed", False, True, [], 0.5, 0.04), "dropped_off_table"),
    ((True, "executed", False, False, [], 0.1, 0.04), "dropped"),
    ((True, "executed", False, False, [], 0.0, 0.0), "missed"),
    ((True, "none_feasible", False, False, [], 0.0, 0.0), "none_feasible"),
])
def test_attempt_causes_say_what_happened(args, cause):
    from pickplace.experiment import attempt_cause

    assert attempt_cause(*args) == cause


def test_playback_shows_each_attempts_cloud_candidates_chosen_grasp_and_path(smoke_run, playback_commands):
    out, rows = smoke_run
    commands = playback_commands((out.parent / "recordings" / "smoke.html").read_text())
    drawn = {c["path"] for c in commands if c.get("type") == "set_object"}
    tracks = {a["path"]: a["clip"]["tracks"] for c in commands if c.get("type") == "set_animation"
              for a in c["animations"]}
    for r in rows:
        name = f"/reasoning/smoke_{r['target']}_{r['attempt']}"
        assert {f"{name}/cloud", f"{name}/candidates/000", f"{name}/chosen/000", f"{name}/path/approach",
                f"{name}/path/carry"} <= drawn, name
        keys = next(t["keys"] for t in tracks[name] if t["name"] == ".visible")
        decided = 30 * r["record"]["sim_times"]["to_grasp"]  # frames: shown from the decision on, then hidden
        assert [k["value"] for k in keys] == [False, True, False]
        assert abs(keys[1]["time"] - decided) <= 1 and keys[2]["time"] > keys[1]["time"]


PROBE = """<script>
setTimeout(() => {  // the scene tree under /reasoning as the browser built it, into the page title
  const out = {};
  (function walk(node, path) {
    for (const [name, child] of Object.entries(node.children)) {
      const p = path + "/" + name;
      child.object.traverse(o => {
        const a = o.geometry && o.geometry.attributes && o.geometry.attributes.position;
        if (a) out[p] = {type: o.type, vertices: Array.from(a.array.slice(0, 6))};
      });
      walk(child, p);
    }
  })(viewer.scene_tree.find(["reasoning"]), "/reasoning");
  document.title = JSON.stringify(out);
}, 2000);
</script>"""


def test_browser_builds_the_chosen_grasp_where_it_was_executed(smoke_run, chromium, tmp_path):
    import html as html_module
    import re

    out, rows = smoke_run
    page = tmp_path / "probe.html"
    page.write_text((out.parent / "recordings" / "smoke.html").read_text().replace("</body>", PROBE + "</body>"))
    dom = chromium("--dump-dom", f"file://{page}").stdout
    scene = json.loads(html_module.unescape(re.search(r"<title>(.*?)</title>", dom, re.S).group(1)))
    for r in rows:
        name = f"/reasoning/smoke_{r['target']}_{r['attempt']}"
        assert scene[f"{name}/cloud"]["type"] == "Points"
        assert scene[f"{name}/candidates/000"]["type"] == "LineSegments"
        chosen = scene[f"{name}/chosen/000"]
        assert chosen["type"] == "LineSegments"
        # the outline's first segment starts at the hand's base: the executed grasp's position X_WG
        np.testing.assert_allclose(chosen["vertices"][:3], np.asarray(r["record"]["grasp"]["X_WG"])[:3, 3],
                                   atol=1e-4)


def test_the_pick_diagram_wires_station_perception_and_sequencer(repo):
    """What README's picture shows (pickplace.draw_diagram): the three systems and the ports between them."""
    from pickplace.draw_diagram import graphviz

    source = graphviz(repo / "scenarios" / "smoke.yaml")
    for name in ("name=station", "name=perception", "name=sequencer", "observation", "camera0.point_cloud_C",
                 "arm.desired_state", "hand.width"):
        assert name in source, name
    assert (repo / "docs" / "pick_diagram.png").stat().st_size > 10_000
