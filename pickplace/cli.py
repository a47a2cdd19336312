"""Command line.

  pickplace run SCENARIO.yaml [--duration S] [--attempts N] [--out DIR] [--meshcat] [--record FILE.html]
  pickplace experiment EXPERIMENT.yaml --generator contact_graspnet|antipodal|module:Name [--workers N]
                       [--executor local|ray] [--record DIR] [--out DIR] [--seed N]
  pickplace replay EXPERIMENT.yaml --reference results/contact_graspnet --generator antipodal --out DIR
"""
from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from pathlib import Path

from grasping.parallel import WorkerDied
from pickplace.scenario import ScenarioError, check_generator_name, load_scenario


def _run(args: argparse.Namespace) -> int:
    from pickplace.simulation import simulate
    from pickplace.station import local_meshcat

    scenario = load_scenario(args.scenario)
    meshcat = None
    if args.meshcat:
        meshcat = local_meshcat()
        print(f"Meshcat is live at {meshcat.web_url()}", flush=True)
    if scenario.targets and args.duration is None:
        _pick_targets(args, scenario, meshcat)
    else:
        _simulate(args, scenario, meshcat, simulate)
    if args.meshcat and args.wait:
        print("Meshcat stays up; press Ctrl+C to quit.", flush=True)
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
    return 0


def _pick_targets(args: argparse.Namespace, scenario, meshcat) -> None:
    """The scenario's targets in order, each with up to ``--attempts`` attempts (the experiment's protocol, its
    rows in ``--out``/attempts.jsonl); one line per target and a summary."""
    import shutil
    import tempfile

    from pickplace.experiment import ExperimentConfig, check_ranges, run_scene

    config = ExperimentConfig(scenes=[str(args.scenario)], max_attempts=args.attempts,
                              max_attempt_time=args.max_attempt_time, seed=scenario.random_seed)
    check_ranges(config, "command line (--attempts, --max-attempt-time)")
    out = args.out if args.out is not None else Path("out") / args.scenario.stem
    results = out / "attempts.jsonl"
    if results.is_file() and not args.resume:
        results.unlink()
    out.mkdir(parents=True, exist_ok=True)
    generator = scenario.grasp_generator.kind
    logging.getLogger("drake").setLevel(logging.WARNING)  # the collision checker's per-attempt notices

    def progress(row):
        print(f"  {row['target']} attempt {row['attempt']}: {row['cause']} ({row['wall_time']:.0f} s)", flush=True)

    with tempfile.TemporaryDirectory() as tmp:
        record_dir = Path(tmp) if args.record else None
        rows = run_scene(args.scenario, 1, generator, config, results, record_dir, progress=progress,
                         meshcat=meshcat)
        if args.record:
            args.record.parent.mkdir(parents=True, exist_ok=True)
            shutil.move(str(Path(tmp) / f"{args.scenario.stem}.html"), args.record)
    picked = 0
    for target in scenario.targets:
        mine = [r for r in rows if r["target"] == target]
        ok = any(r["success"] for r in mine)
        picked += ok
        print(f"{target}: {'picked' if ok else 'not picked'} in {len(mine)} attempt{'s' * (len(mine) != 1)}"
              + ("" if ok or not mine else f" (last: {mine[-1]['cause']})"))
    print(f"{generator}: picked {picked} of {len(scenario.targets)} targets in {len(rows)} attempts; rows in {results}")
    if args.record:
        print(f"Meshcat playback written to {args.record} (open it in a browser; works offline)")


def _simulate(args: argparse.Namespace, scenario, meshcat, simulate) -> None:
    result = simulate(scenario, duration=args.duration, meshcat=meshcat, record=args.record,
                      progress=not args.quiet)
    print(f"simulated {result.simulated_time:.2f} s in {result.wall_time:.2f} s wall "
          f"(real-time factor {result.realtime_factor:.2f}; build {result.build_time:.2f} s)")
    if args.record:
        print(f"Meshcat playback written to {args.record} (open it in a browser; works offline)")


def _experiment(args: argparse.Namespace) -> int:
    import csv

    from pickplace.experiment import load_experiment, read_results, run_experiment, summarize, wall_time
    from pickplace.report import write_report

    config, scenes = load_experiment(args.experiment)
    out_root = args.out
    summaries, rows, walls = {}, {}, {}
    targets = {p.stem: load_scenario(p).targets for p in scenes}
    for generator in args.generator:
        name = results_folder_name(generator)
        out_dir = out_root / name
        t0 = time.perf_counter()
        record_dir = args.record / name if args.record else None
        if record_dir:
            record_dir.mkdir(parents=True, exist_ok=True)
        rows[name] = run_experiment(args.experiment, generator, out_dir, workers=args.workers,
                                    executor=args.executor, record_dir=record_dir, seed=args.seed)
        seconds = time.perf_counter() - t0
        summaries[name] = summarize(rows[name], targets)
        t = summaries[name]["total"]
        print(f"{generator}: success {100 * t['success_rate']:.1f} % ({t['success']}/{t['targets']}), first attempt "
              f"{100 * t['first_attempt_rate']:.1f} %, {t['attempts']} attempts, "
              f"{seconds / 60:.1f} min in this run")
    # Report every generator that has results in the output folder, not only this run's.
    for d in sorted(p for p in out_root.iterdir() if (p / "attempts.jsonl").is_file()):
        if d.name not in summaries:
            rows[d.name] = read_results(d / "attempts.jsonl")
            summaries[d.name] = summarize(rows[d.name], targets)
        walls[d.name] = wall_time(rows[d.name])
    visible = {}
    scenes_csv = Path(args.experiment).resolve().parent / "scenes.csv"
    if scenes_csv.is_file():
        visible = {(r["scene"], r["target"]): float(r["visible_fraction"]) for r in csv.DictReader(open(scenes_csv))}
    report = write_report(out_root, summaries, rows, visible, walls)
    print(f"report: {report}")
    return 0


def _replay(args: argparse.Namespace) -> int:
    from pickplace.replay import replay

    if args.workers < 1:
        raise SystemExit(f"--workers must be >= 1, got {args.workers}")
    rows = replay(args.experiment, args.reference, args.generator, args.out, workers=args.workers,
                  executor=args.executor)
    s = json.loads((args.out / "summary.json").read_text())
    print(f"{args.generator} replayed on the {s['attempts']} first attempts of {args.reference}: "
          f"{s['replayed_success']} succeed (recorded {s['recorded_success']}); both {s['both']}, "
          f"only recorded {s['only_recorded']}, only replayed {s['only_replayed']}; "
          f"failures: {', '.join(f'{k} {v}' for k, v in s['replayed_causes'].items()) or 'none'}")
    print(f"rows: {args.out / 'replay.jsonl'} ({len(rows)})")
    return 0


def _generator_name(value: str) -> str:
    try:
        return check_generator_name(value)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from exc


def results_folder_name(generator: str) -> str:
    """The results subfolder of a generator: its name, ':' (of an import path) as '_'."""
    return generator.replace(":", "_")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="pickplace", description=__doc__)
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="pick a scenario's targets (or, without targets or with --duration, simulate it)")
    run.add_argument("scenario", type=Path, help="scenario YAML file")
    run.add_argument("--duration", type=float, default=None,
                     help="only simulate this many seconds, picking nothing (default: pick the targets, or simulate "
                          "the scenario's simulation_duration when it has none)")
    run.add_argument("--attempts", type=int, default=2, help="attempts per target (the paper's protocol: 2)")
    run.add_argument("--max-attempt-time", type=float, default=60.0, help="simulated seconds per attempt")
    run.add_argument("--out", type=Path, default=None, help="folder of the attempt rows (default out/<scenario>)")
    run.add_argument("--resume", action="store_true", help="keep the attempts already in --out and continue")
    run.add_argument("--meshcat", action="store_true", help="serve live Meshcat visualisation on localhost")
    run.add_argument("--wait", action="store_true", help="with --meshcat: keep serving after the simulation")
    run.add_argument("--record", type=Path, default=None, metavar="FILE.html",
                     help="write a self-contained Meshcat HTML playback")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.set_defaults(func=_run)
    exp = sub.add_parser("experiment", help="the two-attempt pick experiment over a list of scenes")
    exp.add_argument("experiment", type=Path, help="experiment YAML file (scenarios/experiment.yaml)")
    exp.add_argument("--generator", nargs="+", type=_generator_name, default=["contact_graspnet", "antipodal"],
                     help="grasp generators to run, one after the other: contact_graspnet, antipodal or your "
                          "own as an import path module:Name (results in OUT/<name with ':' as '_'>)")
    exp.add_argument("--workers", type=int, default=1, help="scenes simulated in parallel")
    exp.add_argument("--executor", choices=["local", "serial", "ray"], default="local")
    exp.add_argument("--record", type=Path, default=None, metavar="DIR", help="Meshcat HTML playback per scene")
    exp.add_argument("--out", type=Path, default=Path("results"), help="results folder (resumes what is there)")
    exp.add_argument("--seed", type=int, default=None,
                     help="experiment seed instead of the file's (a results folder holds one seed)")
    exp.set_defaults(func=_experiment)
    rep = sub.add_parser("replay", help="each target's first attempt of a recorded experiment, replayed from the "
                                        "scene it saw (paired comparison of generators or settings)")
    rep.add_argument("experiment", type=Path, help="the experiment YAML file the reference ran")
    rep.add_argument("--reference", type=Path, required=True,
                     help="a generator's results folder holding attempts.jsonl (e.g. results/contact_graspnet)")
    rep.add_argument("--generator", type=_generator_name, required=True,
                     help="contact_graspnet, antipodal or an import path module:Name")
    rep.add_argument("--workers", type=int, default=1, help="scenes replayed in parallel")
    rep.add_argument("--executor", choices=["local", "serial", "ray"], default="local")
    rep.add_argument("--out", type=Path, required=True, help="output folder (resumes what is there)")
    rep.set_defaults(func=_replay)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        return args.func(args)
    except (ScenarioError, FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except WorkerDied as e:  # a worker was killed: the rows written so far stay, a rerun resumes
        print(f"error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
