"""kill -9 of an experiment's main process, of one of its workers and of both, each at three moments (while
the workers start, in the middle of an attempt, just after a row was written), each followed by a rerun: the
finished run holds exactly the rows of an uninterrupted run, and no process of a killed run is left."""
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from pickplace.experiment import read_results, run_experiment

pytestmark = pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc; PR_SET_PDEATHSIG")

GENERATOR = "kill_probe:Probe"
PLUGIN = textwrap.dedent('''
    import os
    import time

    import numpy as np
    from grasping.types import GraspSet


    class Probe:
        """No grasps, so that each attempt ends soon after perception ("no_grasp_on_target"); each call leaves
        a file <pid>_<n> in $PROBE_DIR and then waits 0.5 s: the test kills a worker inside an attempt."""

        def predict(self, points_C, segments=None, seed=0, up_C=None):
            directory = os.environ["PROBE_DIR"]
            open(os.path.join(directory, f"{os.getpid()}_{time.monotonic_ns()}"), "w").close()
            time.sleep(0.5)
            return GraspSet(np.zeros((0, 4, 4)), [], [], np.zeros((0, 3)), np.zeros(0, int), "C")
''')
VOLATILE = ("wall_time", "finished_at")  # and record.timings: what an attempt measures of the machine
KILLS = [(who, moment) for moment in ("startup", "mid_attempt", "after_row") for who in ("main", "worker", "both")]


def _stat(pid: int) -> list[str] | None:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()
    except (FileNotFoundError, ProcessLookupError):
        return None


def _descendants(root: int) -> dict[int, str]:
    """pid -> start time of every living descendant of `root` (the start time tells a reused pid apart)."""
    parents = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit() and (s := _stat(int(entry))) is not None and s[0] != "Z":
            parents[int(entry)] = (int(s[1]), s[19])
    found, frontier = {}, [root]
    while frontier:
        pid = frontier.pop()
        for child, (parent, start) in parents.items():
            if parent == pid and child not in found:
                found[child] = start
                frontier.append(child)
    return found


def _alive(pid: int, start: str) -> bool:
    s = _stat(pid)
    return s is not None and s[0] != "Z" and s[19] == start


def _is_worker(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return b"spawn_main" in f.read()
    except FileNotFoundError:
        return False


def _rows(out: Path) -> int:
    return sum(len(f.read_text().splitlines()) for f in (out / "attempts").glob("*.jsonl"))


def _comparable(rows: list[dict]) -> dict[tuple, dict]:
    keyed = {}
    for r in rows:
        key = (r["scene"], r["target"], r["attempt"])
        assert key not in keyed, f"row {key} twice"
        r = {k: v for k, v in r.items() if k not in VOLATILE}
        r["record"] = {k: v for k, v in r["record"].items() if k != "timings"}
        keyed[key] = r
    return keyed


@pytest.fixture
def setup(tmp_path, repo, monkeypatch):
    """Two scenes of two targets (8 attempts), the probe generator importable, and the uninterrupted run."""
    smoke = (repo / "scenarios" / "smoke.yaml").read_text()
    (tmp_path / "a.yaml").write_text(smoke)
    (tmp_path / "b.yaml").write_text(smoke.replace("random_seed: 11", "random_seed: 12"))
    experiment = tmp_path / "experiment.yaml"
    experiment.write_text("scenes: [a.yaml, b.yaml]\nmax_attempts: 2\nmax_attempt_time: 20.0\nseed: 3\n")
    (tmp_path / "kill_probe.py").write_text(PLUGIN)
    probes = tmp_path / "probes"
    probes.mkdir()
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv("PROBE_DIR", str(probes))
    reference = run_experiment(experiment, GENERATOR, tmp_path / "reference", executor="serial")
    assert len(reference) == 8
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path), str(repo), *sys.path])}
    return experiment, probes, env, reference


def test_killed_runs_resume_to_the_uninterrupted_rows(setup, tmp_path):
    experiment, probes, env, reference = setup
    out = tmp_path / "killed"
    command = [sys.executable, "-m", "pickplace.cli", "experiment", str(experiment), "--generator", GENERATOR,
               "--workers", "2", "--out", str(out)]
    rows_per_kill = []
    for who, moment in KILLS:
        rows_before, probes_before = _rows(out / "kill_probe_Probe"), set(os.listdir(probes))
        run = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        seen: dict[int, str] = {}
        victim = None
        deadline = time.monotonic() + 120
        while victim is None:
            assert run.poll() is None, f"the run ended before the {who} kill at {moment}: " + run.stderr.read().decode()
            assert time.monotonic() < deadline, f"no {moment} moment within 120 s"
            seen.update(_descendants(run.pid))
            workers = [p for p in seen if _is_worker(p) and _alive(p, seen[p])]
            new_probes = sorted(set(os.listdir(probes)) - probes_before)
            if moment == "startup" and len(workers) == 2:
                victim = workers[0]
            elif moment == "mid_attempt" and new_probes:
                victim = int(new_probes[0].split("_")[0])  # the worker inside that attempt
            elif moment == "after_row" and _rows(out / "kill_probe_Probe") > rows_before and workers:
                victim = workers[0]
            time.sleep(0.02)
        seen.update(_descendants(run.pid))
        if who in ("main", "both"):
            os.kill(run.pid, signal.SIGKILL)
        if who in ("worker", "both"):
            os.kill(victim, signal.SIGKILL)
        run.wait(timeout=60)
        if who == "worker":  # the run notices, stops its other worker and says so in one line
            assert run.returncode == 1
            message = run.stderr.read().decode().strip().splitlines()[-1]
            assert message.startswith("error: a worker process ended abruptly") and "rerun to resume" in message
        deadline = time.monotonic() + 15
        while any(_alive(p, s) for p, s in seen.items()) and time.monotonic() < deadline:
            time.sleep(0.1)
        left = [p for p, s in seen.items() if _alive(p, s)]
        assert not left, f"after the {who} kill at {moment}, processes {left} outlived the run"
        rows_per_kill.append(_rows(out / "kill_probe_Probe"))
    assert rows_per_kill[-1] < 8, "every kill must interrupt the run"

    finished = subprocess.run(command, env=env, capture_output=True, text=True, timeout=300)
    assert finished.returncode == 0, finished.stderr
    merged = [json.loads(line) for line in (out / "kill_probe_Probe" / "attempts.jsonl").read_text().splitlines()]
    per_scene = [r for f in sorted((out / "kill_probe_Probe" / "attempts").glob("*.jsonl")) for r in read_results(f)]
    assert len(merged) == len(per_scene) == 8
    assert _comparable(merged) == _comparable(reference)  # none lost, none twice, none different
