"""The pick diagram as the code builds it (:func:`pickplace.experiment.make_pick_diagram`), drawn by Graphviz.

    python -m pickplace.draw_diagram [--scenario scenarios/smoke.yaml] [--out docs/pick_diagram.svg]

Needs Graphviz's ``dot`` (Debian: ``apt-get install graphviz``). The station is drawn as one box with its
ports (max_depth 1); README.md shows the result.
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
from pathlib import Path

from grasping.antipodal import AntipodalGenerator
from pickplace.experiment import make_pick_diagram
from pickplace.scenario import load_scenario

REPO = Path(__file__).resolve().parents[1]


def graphviz(scenario_path: Path) -> str:
    """The Graphviz source of the pick diagram of the scenario's first target (drawing builds the diagram, it
    runs nothing: the antipodal generator in it is never called)."""
    scenario = load_scenario(scenario_path)
    target = scenario.targets[0] if scenario.targets else scenario.objects[0].name
    diagram, _, _ = make_pick_diagram(scenario, target, AntipodalGenerator())
    return diagram.GetGraphvizString(max_depth=1)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m pickplace.draw_diagram", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", type=Path, default=REPO / "scenarios" / "smoke.yaml")
    p.add_argument("--out", type=Path, default=REPO / "docs" / "pick_diagram.svg")
    a = p.parse_args(argv)
    dot = shutil.which("dot")
    if dot is None:
        print("error: Graphviz's dot is not installed (Debian: apt-get install graphviz)", file=sys.stderr)
        return 2
    a.out.parent.mkdir(parents=True, exist_ok=True)
    subprocess.run([dot, f"-T{a.out.suffix.lstrip('.') or 'svg'}", "-o", str(a.out)], input=graphviz(a.scenario),
                   text=True, check=True)
    print(f"written {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
