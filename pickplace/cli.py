"""Command line: `pickplace run SCENARIO.yaml [--duration S] [--meshcat] [--record FILE.html]`."""
from __future__ import annotations

import argparse
import logging
import sys
import time
from pathlib import Path

from pickplace.scenario import ScenarioError, load_scenario


def _run(args: argparse.Namespace) -> int:
    from pydrake.geometry import Meshcat

    from pickplace.simulation import simulate

    scenario = load_scenario(args.scenario)
    meshcat = None
    if args.meshcat:
        meshcat = Meshcat()
        print(f"Meshcat is live at {meshcat.web_url()}", flush=True)
    result = simulate(scenario, duration=args.duration, meshcat=meshcat, record=args.record,
                      progress=not args.quiet)
    print(f"simulated {result.simulated_time:.2f} s in {result.wall_time:.2f} s wall "
          f"(real-time factor {result.realtime_factor:.2f}; build {result.build_time:.2f} s)")
    if args.record:
        print(f"Meshcat playback written to {args.record} (open it in a browser; works offline)")
    if args.meshcat and args.wait:
        print("Meshcat stays up; press Ctrl+C to quit.", flush=True)
        try:
            while True:
                time.sleep(1.0)
        except KeyboardInterrupt:
            pass
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="pickplace", description=__doc__)
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="simulate a scenario file")
    run.add_argument("scenario", type=Path, help="scenario YAML file")
    run.add_argument("--duration", type=float, default=None, help="simulated seconds (default: the scenario's)")
    run.add_argument("--meshcat", action="store_true", help="serve live Meshcat visualisation on localhost")
    run.add_argument("--wait", action="store_true", help="with --meshcat: keep serving after the simulation")
    run.add_argument("--record", type=Path, default=None, metavar="FILE.html",
                     help="write a self-contained Meshcat HTML playback")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.set_defaults(func=_run)
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        return args.func(args)
    except (ScenarioError, FileNotFoundError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
