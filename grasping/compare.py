"""Paired comparison of grasp evaluations: is a difference in top-1 / top-10 precision more than noise?

    python -m grasping.compare out/eval_a out/eval_b [--generator contact_graspnet] [--list]
    python -m grasping.compare out/eval --generator contact_graspnet --against antipodal

The arguments are output folders of ``python -m grasping.evaluate`` (or their ``records.json``). Two runs
of one generator (A = the first folder, B = the second), or two generators of one run (``--against``),
are compared on the same visible objects, matched by (scene, view, object id); a run that does not cover
the same objects is an error, and so is one whose objects have other ground-truth counts (``n_gt``) on more
than ``MAX_GT_MISMATCH`` of them (another annotation or dataset). Below that, the runs are paired and the
count is reported: the same dataset made on another CPU differs in a few objects' counts, where floating-point
rounding tips borderline candidates of the annotation (an AMD EPYC's remake of the Intel-made held-out scenes:
29 of 393 objects, 3 of them with another top-1 outcome for the same network). Per measure:

- top-1 analytic, top-1 physics and top-1 physics firm (per object, success or not; firm where both runs
  recorded it): each side's rate with its Wilson 95 %
  interval, the objects B gains and loses against A, and the exact two-sided McNemar p-value (a binomial
  test of the gained against the lost, the only objects that carry information in a paired comparison);
- top-10 analytic (per object, a fraction): the mean paired difference B - A with a 95 % t-interval.

The same rows follow over the graspable objects (at least one ground-truth grasp clear of the scene in
both runs) where both runs recorded ``n_gt``. ``--json FILE`` writes the numbers; ``--list`` prints the objects
gained and lost.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

LEVEL = 0.95
"""Confidence level of every interval."""

BINARY_MEASURES = ("top1_analytic", "top1_physics", "top1_physics_firm")
MAX_GT_MISMATCH = 0.2
"""Largest share of paired objects whose ground-truth counts may differ (another machine's remake of a
dataset); a new annotation changes nearly every object's count."""


def wilson(successes: int, n: int, level: float = LEVEL) -> tuple[float, float]:
    """Wilson score interval of a success rate (successes of n trials); n must be positive."""
    from scipy.stats import binomtest

    if n <= 0:
        raise ValueError(f"a rate's interval needs at least one trial, got n = {n}")
    ci = binomtest(int(successes), int(n)).proportion_ci(confidence_level=level, method="wilson")
    return float(ci.low), float(ci.high)


def mcnemar_p(gained: int, lost: int) -> float:
    """Exact two-sided McNemar p-value: the binomial test of gained vs lost discordant pairs at 1/2."""
    from scipy.stats import binomtest

    if gained + lost == 0:
        return 1.0
    return float(binomtest(int(gained), int(gained + lost), 0.5).pvalue)


def load_objects(path: str | Path, generator: str) -> dict[tuple, dict]:
    """The per-object records of one generator in an evaluation folder (or its records.json), keyed by
    (scene, view, object id)."""
    p = Path(path)
    f = p / "records.json" if p.is_dir() else p
    if not f.is_file():
        raise FileNotFoundError(f"{f}: no such evaluation records (give a `python -m grasping.evaluate` "
                                f"output folder or its records.json)")
    records = json.loads(f.read_text())
    if generator not in records:
        raise KeyError(f"{f}: no generator {generator!r}; it has {sorted(records)}")
    objects = {}
    for o in records[generator]["objects"]:
        key = (int(o["scene"]), int(o["view"]), str(o["object"]))
        if key in objects:
            raise ValueError(f"{f}: generator {generator!r} has object {key} twice")
        objects[key] = o
    if not objects:
        raise ValueError(f"{f}: generator {generator!r} has no visible objects")
    return objects


def paired_binary(a: np.ndarray, b: np.ndarray) -> dict:
    """The rates of two paired success vectors with their intervals, the discordant pairs and McNemar's p."""
    n = len(a)
    gained = int((b & ~a).sum())
    lost = int((a & ~b).sum())
    return {"n": n, "a": float(a.mean()), "a_ci": wilson(int(a.sum()), n), "b": float(b.mean()),
            "b_ci": wilson(int(b.sum()), n), "gained": gained, "lost": lost, "p_value": mcnemar_p(gained, lost)}


def paired_fraction(a: np.ndarray, b: np.ndarray, level: float = LEVEL) -> dict:
    """Means of two paired per-object fractions and the t-interval of their mean difference b - a."""
    from scipy.stats import t

    d = b - a
    n = len(d)
    mean = float(d.mean())
    if n < 2 or not d.std(ddof=1) > 0:
        ci = (mean, mean)  # no spread: every pair differs by the same amount
    else:
        half = float(t.ppf(0.5 + level / 2, n - 1) * d.std(ddof=1) / np.sqrt(n))
        ci = (mean - half, mean + half)
    return {"n": n, "a": float(a.mean()), "b": float(b.mean()), "difference": mean, "difference_ci": ci}


def ground_truth_mismatch(objects_a: dict[tuple, dict], objects_b: dict[tuple, dict]) -> list[tuple]:
    """The objects of both runs whose ground-truth grasp counts (``n_gt``) differ, in key order."""
    return [k for k in sorted(objects_a.keys() & objects_b.keys()) if "n_gt" in objects_a[k]
            and "n_gt" in objects_b[k] and objects_a[k]["n_gt"] != objects_b[k]["n_gt"]]


def compare(objects_a: dict[tuple, dict], objects_b: dict[tuple, dict], names: tuple[str, str] = ("A", "B")) -> dict:
    """Paired statistics of two runs over the same objects: {"all": {measure: ...}, "graspable": {...}}."""
    if objects_a.keys() != objects_b.keys():
        only_a = sorted(objects_a.keys() - objects_b.keys())
        only_b = sorted(objects_b.keys() - objects_a.keys())
        raise ValueError(f"{names[0]} and {names[1]} do not cover the same objects ({len(objects_a)} and "
                         f"{len(objects_b)}; only in {names[0]}: {only_a[:3]}{' ...' if len(only_a) > 3 else ''}; "
                         f"only in {names[1]}: {only_b[:3]}{' ...' if len(only_b) > 3 else ''}): compare runs "
                         f"on the same dataset, scenes and views")
    keys = sorted(objects_a)
    differ = ground_truth_mismatch(objects_a, objects_b)
    if len(differ) > MAX_GT_MISMATCH * len(keys):
        raise ValueError(f"{names[0]} and {names[1]} name the same objects but not the same scenes: {len(differ)} "
                         f"of {len(keys)} objects have other ground-truth grasp counts (n_gt; at most "
                         f"{MAX_GT_MISMATCH:.0%} may, for a dataset remade on another machine), e.g. {differ[0]}: "
                         f"{objects_a[differ[0]]['n_gt']} and {objects_b[differ[0]]['n_gt']}; compare runs on one "
                         f"dataset")
    groups = {"all": keys}
    if all("n_gt" in objects_a[k] and "n_gt" in objects_b[k] for k in keys):
        groups["graspable"] = [k for k in keys if objects_a[k]["n_gt"] > 0 and objects_b[k]["n_gt"] > 0]
    out = {}
    for group, ks in groups.items():
        rows = {}
        for m in BINARY_MEASURES:
            kept = [k for k in ks if objects_a[k].get(m) is not None and objects_b[k].get(m) is not None]
            if kept:  # None throughout a run made with --no-physics; firm is absent from older records
                a = np.array([bool(objects_a[k][m]) for k in kept])
                b = np.array([bool(objects_b[k][m]) for k in kept])
                rows[m] = paired_binary(a, b)
                rows[m]["gained_objects"] = [list(k) for k, x, y in zip(kept, a, b) if y and not x]
                rows[m]["lost_objects"] = [list(k) for k, x, y in zip(kept, a, b) if x and not y]
        if ks:
            rows["top10_analytic"] = paired_fraction(np.array([objects_a[k]["top10_analytic"] for k in ks], float),
                                                     np.array([objects_b[k]["top10_analytic"] for k in ks], float))
        out[group] = rows
    return out


def table(result: dict, names: tuple[str, str]) -> str:
    """Markdown table of a comparison, one row per group and measure."""
    a, b = names
    lines = [f"| objects | measure | {a} | {b} | B - A | gained / lost | p |", "|---|---|---|---|---|---|---|"]
    for group, rows in result.items():
        for m, r in rows.items():
            n = f"{group} ({r['n']})"
            if "p_value" in r:
                lines.append(f"| {n} | {m} | {_pct(r['a'])} [{_pct(r['a_ci'][0])}, {_pct(r['a_ci'][1])}] | "
                             f"{_pct(r['b'])} [{_pct(r['b_ci'][0])}, {_pct(r['b_ci'][1])}] | "
                             f"{100 * (r['b'] - r['a']):+.1f} | {r['gained']} / {r['lost']} | {r['p_value']:.3g} |")
            else:
                lo, hi = r["difference_ci"]
                lines.append(f"| {n} | {m} | {_pct(r['a'])} | {_pct(r['b'])} | {100 * r['difference']:+.1f} "
                             f"[{100 * lo:+.1f}, {100 * hi:+.1f}] | | |")
    return "\n".join(lines)


def _pct(x: float) -> str:
    return f"{100 * x:.1f} %"


def arguments() -> argparse.ArgumentParser:
    """The command line of ``python -m grasping.compare``."""
    p = argparse.ArgumentParser(prog="python -m grasping.compare", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", help="one or two grasping.evaluate output folders (or records.json files)")
    p.add_argument("--generator", default="contact_graspnet", help="generator of A (default %(default)s)")
    p.add_argument("--against", default="", help="generator of B; default: --generator in the second run")
    p.add_argument("--json", default="", help="also write the numbers to this file")
    p.add_argument("--list", action="store_true", help="print the objects gained and lost")
    return p


def main(argv: list[str] | None = None) -> int:
    a = arguments().parse_args(argv)
    if len(a.runs) > 2:
        raise SystemExit(f"give one or two evaluation runs, got {len(a.runs)}: {a.runs}")
    run_b = a.runs[-1]
    gen_b = a.against or a.generator
    if len(a.runs) == 1 and not a.against:
        raise SystemExit("with one run, name the second generator with --against (e.g. --against antipodal)")
    names = (f"{a.runs[0]}:{a.generator}", f"{run_b}:{gen_b}")
    try:
        objects_a, objects_b = load_objects(a.runs[0], a.generator), load_objects(run_b, gen_b)
        result = compare(objects_a, objects_b, names)
    except (FileNotFoundError, KeyError, ValueError) as e:
        raise SystemExit(f"grasping.compare: {e.args[0] if e.args else e}") from None
    differ = ground_truth_mismatch(objects_a, objects_b)
    print(f"A = {names[0]}\nB = {names[1]}\n")
    if differ:
        print(f"note: {len(differ)} of {len(objects_a)} objects have other ground-truth grasp counts in A and B "
              f"(the dataset remade on another machine?), e.g. {differ[0]}: {objects_a[differ[0]]['n_gt']} and "
              f"{objects_b[differ[0]]['n_gt']}; paired all the same\n")
    print(table(result, ("A", "B")))
    if a.list:
        for group, rows in result.items():
            for m, r in rows.items():
                if "gained_objects" in r:
                    print(f"\n{group}, {m}: gained {r['gained_objects']}\n{group}, {m}: lost {r['lost_objects']}")
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        Path(a.json).write_text(json.dumps({"a": names[0], "b": names[1], "level": LEVEL,
                                            "n_gt_differs": len(differ), **result}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
