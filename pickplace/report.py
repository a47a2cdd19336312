"""The experiment report: the paper's table (success, first attempt, attempts), per-scene
breakdown, failure causes, timings, PNG plots; next to each other for every generator run."""
from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np

from grasping.files import write_atomically
from pickplace.experiment import DISPLACED, strict_json

PAPER = {"Contact-GraspNet (paper, real robot)": (90.20, 84.31, 59),
         "6-DOF GraspNet + CollisionNet (paper)": (80.39, 68.63, 67)}


def _plots(summaries: dict[str, dict], rows: dict[str, list[dict]], out_dir: Path) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    generators = list(summaries)
    scenes = list(next(iter(summaries.values()))["scenes"])
    fig, ax = plt.subplots(figsize=(9, 3.5))
    width = 0.8 / max(1, len(generators))
    for k, g in enumerate(generators):
        rates = [100 * summaries[g]["scenes"][s]["success_rate"] for s in scenes]
        ax.bar(np.arange(len(scenes)) + k * width, rates, width, label=g)
    ax.set_xticks(np.arange(len(scenes)) + width * (len(generators) - 1) / 2, [s.replace("scene_", "") for s in scenes])
    ax.set_xlabel("scene")
    ax.set_ylabel("targets picked [%]")
    ax.set_ylim(0, 105)
    ax.legend(loc="lower right")
    ax.set_title("Success per scene (within two attempts)")
    fig.tight_layout()
    fig.savefig(out_dir / "success_per_scene.png", dpi=120)
    plt.close(fig)
    files.append("success_per_scene.png")

    causes = sorted({c for g in generators for c in summaries[g]["total"]["failure_causes"]})
    if causes:
        fig, ax = plt.subplots(figsize=(9, 3.5))
        for k, g in enumerate(generators):
            counts = [summaries[g]["total"]["failure_causes"].get(c, 0) for c in causes]
            ax.barh(np.arange(len(causes)) + k * width, counts, width, label=g)
        ax.set_yticks(np.arange(len(causes)) + width * (len(generators) - 1) / 2, causes)
        ax.set_xlabel("failed attempts")
        ax.legend(loc="lower right")
        ax.set_title("Failure causes")
        fig.tight_layout()
        fig.savefig(out_dir / "failure_causes.png", dpi=120)
        plt.close(fig)
        files.append("failure_causes.png")

    stages = ["perceive", "generate", "filter", "plan"]
    fig, ax = plt.subplots(figsize=(9, 3.0))
    for k, g in enumerate(generators):
        medians = [np.median([r["record"]["timings"].get(s, np.nan) for r in rows[g]] or [np.nan]) for s in stages]
        ax.bar(np.arange(len(stages)) + k * width, medians, width, label=g)
    ax.set_xticks(np.arange(len(stages)) + width * (len(generators) - 1) / 2, stages)
    ax.set_ylabel("median wall time per attempt [s]")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out_dir / "stage_times.png", dpi=120)
    plt.close(fig)
    files.append("stage_times.png")
    return files


def code_versions(rows: dict[str, list[dict]]) -> dict[str, list[str]]:
    """Per generator, the code versions its attempt rows record ("unrecorded" for rows without one)."""
    return {g: sorted({r.get("commit") or "unrecorded" for r in rs}) for g, rs in rows.items()}


def filter_rejections(rows: list[dict]) -> Counter:
    """The filter's reasons (pickplace.feasibility.Reason values) summed over the `none_feasible` attempts."""
    counts = Counter()
    for r in rows:
        if r.get("cause") == "none_feasible":
            counts.update(r.get("record", {}).get("reasons", {}))
    return counts


def write_report(results_dir: Path, summaries: dict[str, dict], rows: dict[str, list[dict]],
                 visible: dict[tuple[str, str], float] | None = None, wall_times: dict[str, dict] | None = None
                 ) -> Path:
    """Writes results_dir/report.md, summary.json and the plots; returns the report path."""
    results_dir = Path(results_dir)
    results_dir.mkdir(parents=True, exist_ok=True)
    write_atomically(results_dir / "summary.json", strict_json(summaries, indent=1) + "\n")
    plots = _plots(summaries, rows, results_dir)
    lines = ["# Cluttered-table pick experiment", ""]
    versions = code_versions(rows)
    every = sorted({v for vs in versions.values() for v in vs})
    if len(every) == 1:
        lines += [f"Code commit `{every[0]}` for every attempt; all generators below ran on the same scenes, seeds "
                  "and protocol.", ""]
    elif every:
        mixed = "; ".join(f"{g}: {', '.join(vs)}" for g, vs in versions.items())
        lines += [f"Attempts come from more than one code version ({mixed}): compare with care.", ""]
    lines += ["| method | success | first attempt | attempts | targets |", "|---|---|---|---|---|"]
    for g, s in summaries.items():
        t = s["total"]
        lines.append(f"| {g} (this run) | {100 * t['success_rate']:.2f} % ({t['success']}) | "
                     f"{100 * t['first_attempt_rate']:.2f} % ({t['first_attempt']}) | {t['attempts']} | "
                     f"{t['targets']} |")
    for name, (success, first, attempts) in PAPER.items():
        lines.append(f"| {name} | {success:.2f} % | {first:.2f} % | {attempts} | 51 |")
    lines.append("")
    if wall_times:
        lines += ["Time from the attempt rows (elapsed while attempts ran, parallel workers counted once; and "
                  "summed over attempts): " + ", ".join(
                      f"{g} {t['elapsed'] / 60:.1f} min elapsed" + (f" ({t['rows_timed']} of {t['rows']} rows timed)"
                                                                   if t["rows_timed"] < t["rows"] else "")
                      + f", {t['attempts'] / 60:.1f} min of attempts" for g, t in wall_times.items()), ""]
    lines += ["## Per scene", "",
              "| scene | " + " | ".join(f"{g}: picked / targets (attempts)" for g in summaries) + " |",
              "|---|" + "---|" * len(summaries)]
    for scene in next(iter(summaries.values()))["scenes"]:
        cells = [f"{s['scenes'][scene]['success']} / {s['scenes'][scene]['targets']} ({s['scenes'][scene]['attempts']})"
                 for s in summaries.values()]
        lines.append(f"| {scene} | " + " | ".join(cells) + " |")
    lines += ["", "## Failure causes", ""]
    for g, s in summaries.items():
        causes = s["total"]["failure_causes"]
        lines.append(f"- {g}: " + (", ".join(f"{c} {n}" for c, n in sorted(causes.items(), key=lambda x: -x[1]))
                                   or "none"))
        rejected = filter_rejections(rows.get(g, []))
        if rejected:
            total = sum(rejected.values())
            lines.append(f"  - {g}, what rejected the grasps of its `none_feasible` attempts: " + ", ".join(
                f"{reason} {100 * n / total:.0f} %" for reason, n in rejected.most_common()) + f" (of {total})")
    moved = ", ".join(f"{g} {s['total'].get('displacing_attempts', 0)} of {s['total']['attempts']}"
                      for g, s in summaries.items())
    lines += ["", f"Attempts that moved another object by more than {DISPLACED * 100:g} cm (whatever their outcome): "
              f"{moved}."]
    lines += ["", "Causes: `no_grasp_on_target` (the generator proposed nothing on the target), `none_feasible` "
              "(every grasp rejected by IK / collision filtering), `planning_failed`, `missed` (the hand closed "
              "on nothing or lost the object while lifting), `dropped` (held after the lift, back on the table, not in "
              "the bin), `dropped_off_table` (the same, but the target fell off the table: no further attempt), "
              "`knocked_object_off_table`, `target_not_visible`, `target_moved_before_perception` (not seen, and "
              "it had rolled or fallen from where it stood), `timeout`.", ""]
    lines += [f"![{p}]({p})" for p in plots]
    if visible:
        lines += ["", "## Attempts", "", "| scene | target | visible | " + " | ".join(summaries) + " |",
                  "|---|---|---|" + "---|" * len(summaries)]
        for (scene, target), fraction in visible.items():
            cells = []
            for g in summaries:
                tries = [r for r in rows[g] if r["scene"] == scene and r["target"] == target]
                cells.append(", ".join("ok" if r["success"] else r["cause"] for r in tries) or "-")
            lines.append(f"| {scene} | {target} | {fraction:.2f} | " + " | ".join(cells) + " |")
    path = results_dir / "report.md"
    write_atomically(path, "\n".join(lines) + "\n")
    return path
