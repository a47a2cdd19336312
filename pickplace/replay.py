"""Paired comparison on a recorded experiment: each target's first attempt, replayed from its recorded scene.

One run of the two-attempt protocol compares two pipelines poorly: every attempt leaves the scene to the
next, so a change in one attempt moves all the later ones, and 51 picks carry about +-7 points of noise.
A replay holds the situations fixed instead: for each target of a reference run, the objects are put back
where that run's previous attempt left them (targets that failed earlier removed, as the protocol does)
and one attempt is simulated with the same seed, with the generator and code of now. Recorded and
replayed outcomes then form pairs on the same 51 situations, and only the pairs that differ carry
information. Replaying with the reference's own code and generator reproduces its outcomes (an attempt
is a pure function of scene, poses, target and seed; see pickplace.experiment).

Output folder: ``attempts/<scene>.jsonl`` (appended per attempt; rerunning skips what is there) and
``replay.jsonl`` (all rows) and ``summary.json`` (the paired counts).
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

from grasping.files import write_atomically
from pickplace.experiment import (
    append_result,
    attempt_seed,
    code_version,
    initial_poses,
    json_line,
    load_experiment,
    read_results,
    run_attempt,
    strict_json,
)
from pickplace.scenario import load_scenario
from pickplace.sequencer import make_grasp_generator

log = logging.getLogger(__name__)


def first_attempt_states(rows: list[dict]) -> list[dict]:
    """For each target's first attempt in a reference run's rows (in their order), the scene state it
    started from: ``{"scene", "target", "seed", "recorded" (its cause), "poses"}``; ``poses`` is None for
    a scene's first attempt (the scenario's own poses)."""
    states, seen = [], set()
    for i, row in enumerate(rows):
        key = (row["scene"], row["target"])
        if key in seen:
            continue
        seen.add(key)
        earlier = [r for r in rows[:i] if r["scene"] == row["scene"]]
        poses = None
        if earlier:
            failed = {r["target"] for r in earlier} - {r["target"] for r in earlier if r["success"]}
            poses = {n: p for n, p in earlier[-1]["poses_after"].items() if n not in failed}
        states.append({"scene": row["scene"], "target": row["target"], "seed": row["seed"],
                       "recorded": row["cause"], "poses": poses})
    return states


def _scene_task(task):
    """The replays of one scene in a worker process, appended to the scene's own JSONL file."""
    scene_path, generator, states, max_time, out_file, commit, reference_commit = task
    logging.getLogger("drake").setLevel(logging.WARNING)
    scenario = load_scenario(scene_path)
    done = {r["target"] for r in read_results(out_file)}
    grasp_generator = None
    for state in states:
        if state["target"] in done:
            continue
        if grasp_generator is None:
            grasp_generator = make_grasp_generator(scenario.grasp_generator, generator)
        poses = state["poses"] if state["poses"] is not None else initial_poses(scenario)
        result = run_attempt(scenario, state["scene"], poses, state["target"], 1, grasp_generator, state["seed"],
                             max_time)
        row = result.to_json()
        row.update(recorded=state["recorded"], generator=generator, commit=commit,
                   reference_commit=reference_commit)
        append_result(out_file, row)
        print(f"replay {generator} {row['scene']} {row['target']}: {row['cause']} (recorded {row['recorded']})",
              flush=True)
    return str(out_file)


def replay(experiment_path: Path, reference_dir: Path, generator: str, out_dir: Path, workers: int = 1,
           executor: str = "local") -> list[dict]:
    """Replays every target's first attempt of ``reference_dir/attempts.jsonl`` with ``generator``."""
    from tqdm import tqdm

    from grasping.parallel import map_tasks

    reference = Path(reference_dir) / "attempts.jsonl"
    rows = read_results(reference)
    if not rows:
        raise FileNotFoundError(f"{reference}: no recorded attempts to replay (run `pickplace experiment` first)")
    config, scenes = load_experiment(experiment_path)
    by_name = {p.stem: p for p in scenes}
    unknown = sorted({r["scene"] for r in rows} - set(by_name))
    if unknown:
        raise ValueError(f"{reference}: scenes {unknown} are not in {experiment_path}")
    states = first_attempt_states(rows)
    index = {p.stem: i + 1 for i, p in enumerate(scenes)}
    targets = {name: load_scenario(by_name[name]).targets for name in {s["scene"] for s in states}}
    for s in states:  # the seed the experiment would give (checks that the reference ran this protocol)
        order = targets[s["scene"]]
        if s["target"] not in order or \
                attempt_seed(config.seed, index[s["scene"]], order.index(s["target"]), 1) != s["seed"]:
            raise ValueError(f"{reference}: {s['scene']}/{s['target']} was not recorded with the seeds of "
                             f"{experiment_path} (seed {s['seed']})")
    out_dir = Path(out_dir)
    commit = code_version()
    reference_commits = sorted({r.get("commit", "") for r in rows})
    tasks = [(str(by_name[name]), generator, [s for s in states if s["scene"] == name], config.max_attempt_time,
              out_dir / "attempts" / f"{name}.jsonl", commit, ",".join(reference_commits))
             for name in dict.fromkeys(s["scene"] for s in states)]
    t0 = time.perf_counter()
    with tqdm(total=len(tasks), desc=f"replay {generator}: scenes", unit="scene") as bar:
        for _ in map_tasks(_scene_task, tasks, executor=executor, workers=workers):
            bar.update(1)
    order = {(s["scene"], s["target"]): i for i, s in enumerate(states)}
    out = sorted((r for t in tasks for r in read_results(t[4])), key=lambda r: order[(r["scene"], r["target"])])
    write_atomically(out_dir / "replay.jsonl", "".join(json_line(r) for r in out))
    summary = compare(out)
    summary.update(generator=generator, reference=str(reference_dir), reference_commits=reference_commits,
                   commit=commit)
    write_atomically(out_dir / "summary.json", strict_json(summary, indent=1) + "\n")
    log.info("replay %s: %d attempts in %.0f s", generator, len(out), time.perf_counter() - t0)
    return out


def compare(rows: list[dict]) -> dict:
    """Paired counts of replayed rows: successes recorded and replayed, the pairs where both or only one
    succeeded, and the replayed failure causes."""
    rec = [r["recorded"] == "success" for r in rows]
    new = [r["success"] for r in rows]
    causes: dict[str, int] = {}
    for r in rows:
        if not r["success"]:
            causes[r["cause"]] = causes.get(r["cause"], 0) + 1
    return {"attempts": len(rows), "recorded_success": sum(rec), "replayed_success": sum(new),
            "both": sum(a and b for a, b in zip(rec, new)),
            "only_recorded": sum(a and not b for a, b in zip(rec, new)),
            "only_replayed": sum(b and not a for a, b in zip(rec, new)),
            "same_cause": sum(r["recorded"] == r["cause"] for r in rows),
            "replayed_causes": dict(sorted(causes.items(), key=lambda kv: -kv[1]))}
