"""Malformed-input fuzzing of the scenario / experiment loaders and of ``predict`` (issue 22).

    python tests/fuzzing.py [--files 2600] [--predict 2600] [--seed 0] [--json out/fuzz.json]

Each case is one mutation of a valid input, drawn from a ``random.Random`` (the suite's property tests in
``test_fuzz.py`` drive the same functions from hypothesis), with the outcome it must have:

- scenario and experiment files: a shipped file with one leaf replaced (non-finite, a wrong type, a number
  outside the range its dataclass declares, or one inside it), an unknown key, a key given twice, a
  scene listed twice or missing, deep nesting or an alias bomb. Invalid cases must raise ScenarioError
  in one line that starts with the file and names the key; valid ones must load.
- ``predict`` of both generators: a small table-top cloud with bad shapes, dtypes, magnitudes, segments,
  ``up_C`` or seeds (ValueError naming the argument), degenerate clouds (an empty result), or harmless
  changes (a permutation, NaN rows, a subset; a valid result: finite, orthonormal, widths in range).

A case that raises anything else counts as a traceback, one past ``TIME_LIMIT`` seconds as a hang, an
invalid case that loads as accepted-invalid, a valid case refused as refused-valid. The script prints
the counts and writes them as JSON; it exits 1 if any is not 0.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import random
import signal
import sys
import time
import typing
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = REPO / "scenarios"
TIME_LIMIT = 10.0
"""[s] A case that takes longer is a hang."""
MALFORMED_SHARE = 0.8
"""Share of predict cases with a malformed argument (the others are degenerate or harmless clouds)."""


@dataclass
class Case:
    """One generated input: ``text`` (a file) or ``call`` (predict keyword arguments), whether it is valid,
    and for an invalid one the key (file) or argument (predict) its error must name."""
    kind: str
    valid: bool
    key: str
    text: str = ""
    call: dict | None = None
    what: str = ""


# ---------------------------------------------------------------------------------------------- YAML


class _Dumper(yaml.SafeDumper):
    """Writes the loader's tagged mappings ({"_tag": "Rpy", ...}) back as Drake's tags (!Rpy {...})."""


def _represent_dict(dumper, data):
    if "_tag" in data:
        body = {k: v for k, v in data.items() if k != "_tag"}
        if "_items" in body:
            return dumper.represent_sequence("!" + data["_tag"], body["_items"], flow_style=True)
        if "_scalar" in body:
            return dumper.represent_scalar("!" + data["_tag"], str(body["_scalar"]))
        return dumper.represent_mapping("!" + data["_tag"], body, flow_style=True)
    return dumper.represent_dict(data)


def _represent_float(dumper, value):
    if math.isnan(value):
        return dumper.represent_scalar("tag:yaml.org,2002:float", ".nan")
    if math.isinf(value):
        return dumper.represent_scalar("tag:yaml.org,2002:float", ".inf" if value > 0 else "-.inf")
    return dumper.represent_scalar("tag:yaml.org,2002:float", repr(float(value)))


_Dumper.add_representer(dict, _represent_dict)
_Dumper.add_representer(float, _represent_float)


def dump(raw: dict) -> str:
    return yaml.dump(raw, Dumper=_Dumper, sort_keys=False, default_flow_style=None, width=200)


def load_raw(path: Path) -> dict:
    from pickplace.scenario import _TagTolerantLoader

    return yaml.load(path.read_text(), Loader=_TagTolerantLoader)


def leaves(value, where: str = "") -> list[tuple[str, list, object]]:
    """(key path, access path, value) of every scalar in the raw YAML, in the loaders' key notation."""
    out = []
    if isinstance(value, dict):
        for k, v in value.items():
            if k in ("_tag", "_items", "_scalar"):
                continue
            out += [(p, [k, *a], x) for p, a, x in leaves(v, f"{where + '.' if where else ''}{k}")]
    elif isinstance(value, list):
        for i, v in enumerate(value):
            out += [(p, [i, *a], x) for p, a, x in leaves(v, f"{where}[{i}]")]
    else:
        out.append((where, [], value))
    return out


def _set(raw, access: list, value):
    node = raw
    for k in access[:-1]:
        node = node[k]
    node[access[-1]] = value


def field_range(schema, access: list):
    """The ``Range`` and the Python type a leaf's dataclass field declares, or (None, None)."""
    tp = schema
    rng = None
    for i, k in enumerate(access):
        if isinstance(k, int):
            tp = typing.get_args(tp)[0] if typing.get_origin(tp) is list else None
            continue
        ranges = getattr(tp, "RANGES", None)
        hints = typing.get_type_hints(tp) if isinstance(tp, type) and hasattr(tp, "__dataclass_fields__") else None
        if hints is None or k not in hints:
            return None, None
        rng = ranges.get(k) if ranges is not None and i == len(access) - 1 or (
            ranges is not None and i == len(access) - 2 and isinstance(access[-1], int)) else None
        tp = hints[k]
    base = tp
    if typing.get_origin(base) is typing.Union:
        args = [a for a in typing.get_args(base) if a is not type(None)]
        base = args[0] if len(args) == 1 else None
    return rng, base


NON_FINITE = [float("nan"), float("inf"), float("-inf")]
WRONG_TYPES = ["abc", "1.0", True, None, [1.0, 2.0], {"x": 1}]
CROSS_FIELD = ("region_edge", "z_near", "z_far", "clipping_near", "clipping_far")
"""Fields whose valid values depend on another field: only invalid mutations are drawn for them."""


def _outside(rng, r, is_int: bool):
    choices = [r.hi * 10 + 1 if r.hi > 0 else r.hi + 1]
    if r.open_lo:
        choices.append(r.lo)
    choices.append(r.lo - (1 if is_int else max(abs(r.lo), 1.0) * 0.5 + 0.1))
    value = rng.choice(choices)
    return int(value) if is_int else float(value)


def _inside(rng, r, is_int: bool):
    lo, hi = r.lo, min(r.hi, r.lo + 1e6)
    if is_int:
        return rng.randint(int(math.ceil(lo + (1 if r.open_lo else 0))), int(hi))
    value = rng.uniform(lo, hi)
    return value if value > lo or not r.open_lo else hi


def scenario_case(rng: random.Random, path: Path | None = None) -> Case:
    """One mutation of a shipped scenario file (module docstring)."""
    from pickplace.scenario import Scenario

    path = path or rng.choice(sorted(SCENARIOS.glob("scene_*.yaml")) + [SCENARIOS / "smoke.yaml",
                                                                         SCENARIOS / "demo.yaml"])
    raw = load_raw(path)
    numeric = [(p, a, v) for p, a, v in leaves(raw) if isinstance(v, (int, float)) and not isinstance(v, bool)]
    mode = rng.choice(["non_finite", "wrong_type", "outside", "inside", "inside", "unknown_key", "twice",
                       "bomb", "deep", "string_to_number"])
    if mode == "non_finite":
        key, access, _ = rng.choice(numeric)
        _set(raw, access, rng.choice(NON_FINITE))
        return Case("scenario", False, key, dump(raw), what=mode)
    if mode == "wrong_type":
        key, access, value = rng.choice(numeric)
        bad = rng.choice(WRONG_TYPES if isinstance(access[-1], int) else [w for w in WRONG_TYPES if w is not None])
        _set(raw, access, copy.deepcopy(bad))
        return Case("scenario", False, key, dump(raw), what=f"{mode} {bad!r}")
    if mode == "string_to_number":
        strings = [(p, a, v) for p, a, v in leaves(raw) if isinstance(v, str) and not str(a[-1]).startswith("_")]
        key, access, _ = rng.choice(strings)
        _set(raw, access, rng.choice([3, 2.5]))
        return Case("scenario", False, key, dump(raw), what=mode)
    if mode in ("outside", "inside"):
        ranged = []
        for key, access, value in numeric:
            r, tp = field_range(Scenario, access)
            if r is not None and not (mode == "inside" and any(c in key for c in CROSS_FIELD)):
                ranged.append((key, access, r, tp))
        key, access, r, tp = rng.choice(ranged)
        is_int = tp is int
        value = _outside(rng, r, is_int) if mode == "outside" else _inside(rng, r, is_int)
        _set(raw, access, value)
        return Case("scenario", mode == "inside", key, dump(raw), what=f"{mode} {value!r}")
    if mode == "unknown_key":
        maps = [([], raw)] + [(a[:-1], None) for _, a, _ in leaves(raw) if len(a) > 1 and isinstance(a[-1], str)]
        access = rng.choice(maps)[0]
        node = raw
        for k in access:
            node = node[k]
        node["colour_of_the_sky"] = 1
        where = "".join(f"[{k}]" if isinstance(k, int) else f".{k}" for k in access).lstrip(".")
        return Case("scenario", False, f"{where + '.' if where else ''}colour_of_the_sky", dump(raw), what=mode)
    text = path.read_text()
    if mode == "twice":
        first = [line for line in text.splitlines() if line and not line[0].isspace() and ":" in line
                 and not line.startswith("#")]
        line = rng.choice(first)
        return Case("scenario", False, line.split(":")[0], text + "\n" + line + "\n", what=mode)
    if mode == "bomb":
        bomb = "a0: &a0 [x, x, x, x, x, x, x, x, x]\n" + "".join(
            f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]\n" for i in range(1, 9))
        return Case("scenario", False, "", bomb + "targets: *a8\n", what=mode)
    depth = rng.choice([200, 1000, 5000])
    return Case("scenario", False, "", text + "random_seed: " + "[" * depth + "]" * depth + "\n", what=mode)


def experiment_case(rng: random.Random) -> Case:
    """One mutation of ``scenarios/experiment.yaml`` (module docstring)."""
    from pickplace.experiment import ExperimentConfig

    raw = load_raw(SCENARIOS / "experiment.yaml")
    raw["scenes"] = [f"../{scene}" for scene in raw["scenes"]]  # the case is written one folder down
    mode = rng.choice(["non_finite", "wrong_type", "outside", "inside", "empty", "twice_scene", "missing_scene",
                       "unknown_key"])
    numeric = [k for k in ("max_attempts", "max_attempt_time", "seed")]
    key = rng.choice(numeric)
    if mode == "non_finite":
        raw[key] = rng.choice(NON_FINITE)
    elif mode == "wrong_type":
        raw[key] = copy.deepcopy(rng.choice([w for w in WRONG_TYPES if w is not None]))
    elif mode in ("outside", "inside"):
        r = ExperimentConfig.RANGES[key]
        is_int = key != "max_attempt_time"
        raw[key] = _outside(rng, r, is_int) if mode == "outside" else _inside(rng, r, is_int)
    elif mode == "empty":
        raw["scenes"], key = [], "scenes"
    elif mode == "twice_scene":
        i = rng.randrange(len(raw["scenes"]))
        raw["scenes"].append(raw["scenes"][i].replace("../", "../../scenarios/"))
        key = f"scenes[{len(raw['scenes']) - 1}]"
    elif mode == "missing_scene":
        i = rng.randrange(len(raw["scenes"]))
        raw["scenes"][i] = "no_such_scene.yaml"
        key = f"scenes[{i}]"
    else:
        raw["max_attempt"] = 2
        key = "max_attempt"
    return Case("experiment", mode == "inside", key, dump(raw), what=f"{mode} {raw.get(key, '')!r}"[:60])


def _attempt(case: Case, call, error: type, names_it) -> tuple[str, str, object]:
    """Run ``call()`` under the time limit: ("returned", "", its result), or the outcome of the error it raised:
    refused_valid, unnamed (``names_it(message)`` false, or several lines), ok (an invalid case refused as it
    should be), hang or traceback (anything but ``error``)."""
    try:
        with _time_limit(TIME_LIMIT):
            return "returned", "", call()
    except _Hang:
        return "hang", case.what, None
    except error as exc:
        msg = str(exc)
        if case.valid:
            return "refused_valid", f"{case.what}: {msg}"[:300], None
        if "\n" in msg or not names_it(msg):
            return "unnamed", f"{case.key} {case.what}: {msg}"[:300], None
        return "ok", "", None
    except Exception as exc:  # anything else is a traceback a user would see
        return "traceback", f"{case.key} {case.what}: {type(exc).__name__}: {exc}"[:300], None


def run_file_case(case: Case, folder: Path) -> tuple[str, str]:
    """(outcome, detail): ok, accepted_invalid, refused_valid, traceback, hang, unnamed (an error that does not
    name the key or spans lines)."""
    from pickplace.experiment import load_experiment
    from pickplace.scenario import ScenarioError, load_scenario

    path = folder / f"fuzz_{case.kind}.yaml"
    path.write_text(case.text)
    loader = load_scenario if case.kind == "scenario" else load_experiment
    named = case.key.split("[")[0] if case.key else ""
    outcome, detail, _ = _attempt(case, lambda: loader(path), ScenarioError,
                                  lambda msg: msg.startswith(str(path)) and (not named or named in msg))
    if outcome != "returned":
        return outcome, detail
    return ("ok", "") if case.valid else ("accepted_invalid", f"{case.key} {case.what}")


# ---------------------------------------------------------------------------------------------- predict


def predict_case(rng: random.Random, n: int = 1500) -> Case:
    """One call of ``predict`` on a table-top cloud of ``n`` points with one argument mutated."""
    from grasping.synthetic import table_top_cloud

    cloud = table_top_cloud(n, seed=rng.randrange(4)).points_C
    segments = np.where(cloud[:, 2] < cloud[:, 2].max() - 0.01, 0, -1).astype(np.int64)
    call = {"points_C": cloud, "segments": segments, "seed": rng.randrange(100), "up_C": [0.0, -0.6, -0.8]}
    malformed = ["shape", "dtype", "huge", "segments_shape", "segments_dtype", "up", "seed"]
    fine = ["identical", "few", "all_nan", "permute", "nan_rows", "subset", "no_segments"]
    mode = rng.choice(malformed if rng.random() < MALFORMED_SHARE else fine)
    key, valid = "", True
    if mode == "shape":
        call["points_C"] = rng.choice([cloud[:, :2], cloud.reshape(-1), cloud[None], np.zeros((0,))])
        key, valid = "points_C", False
    elif mode == "dtype":
        call["points_C"] = rng.choice([cloud.astype(str), cloud.astype(complex), np.full(cloud.shape, "x", dtype=object)])
        key, valid = "points_C", False
    elif mode == "huge":
        call["points_C"] = cloud * rng.choice([1e4, -1e6, 1e20, 1e39, 1e308])
        key, valid = "points_C", False
    elif mode == "segments_shape":
        call["segments"] = rng.choice([segments[:-1], segments[None], np.zeros((n, 2), np.int64)])
        key, valid = "segments", False
    elif mode == "segments_dtype":
        call["segments"] = rng.choice([segments.astype(float) + 0.5, segments.astype(str)])
        key, valid = "segments", False
    elif mode == "up":
        call["up_C"] = rng.choice(["up", [0, 0, 0], [np.nan, 0, 1], [1, 2], [np.inf, 0, 0], [[0, 0, 1]]])
        key, valid = "up_C", False
    elif mode == "seed":
        call["seed"] = rng.choice([-1, 1.5, True, "3", None, np.float64(2.0)])
        key, valid = "seed", False
    elif mode == "identical":
        call["points_C"] = np.repeat(cloud[:1], n, axis=0)
        key = "empty"
    elif mode == "few":
        call["points_C"], call["segments"] = cloud[:rng.randrange(0, 10)], None
        key = "empty"
    elif mode == "all_nan":
        call["points_C"] = np.full_like(cloud, np.nan)
        key = "empty"
    elif mode == "permute":
        order = np.random.default_rng(rng.randrange(1000)).permutation(n)
        call["points_C"], call["segments"] = cloud[order], segments[order]
    elif mode == "nan_rows":
        pts = cloud.copy()
        pts[np.random.default_rng(rng.randrange(1000)).random(n) < 0.3] = np.nan
        call["points_C"] = pts
    elif mode == "subset":
        k = rng.randrange(200, n)
        call["points_C"], call["segments"] = cloud[:k], segments[:k]
    else:
        call["segments"] = None
    return Case("predict", valid, key, call=call, what=mode)


def run_predict_case(case: Case, generator) -> tuple[str, str]:
    """(outcome, detail) of one predict case on ``generator`` (outcomes as :func:`run_file_case`, plus
    ``garbage``: a valid call whose grasps are not finite, orthonormal and within the hand's widths, or
    grasps for a degenerate cloud)."""
    from grasping import gripper

    outcome, detail, grasps = _attempt(case, lambda: generator.predict(**case.call), ValueError,
                                       lambda msg: case.key in msg)
    if outcome != "returned":
        return outcome, detail
    if not case.valid:
        return "accepted_invalid", f"{case.key} {case.what}"
    if case.key == "empty":
        return ("ok", "") if len(grasps) == 0 else ("garbage", f"{case.what}: {len(grasps)} grasps")
    R = grasps.X[:, :3, :3]
    if len(grasps) and not (np.isfinite(grasps.X).all() and np.allclose(R @ R.transpose(0, 2, 1), np.eye(3), atol=1e-6)
                            and np.all((grasps.widths >= 0) & (grasps.widths <= gripper.MAX_OPENING))):
        return "garbage", case.what
    return "ok", ""


# ---------------------------------------------------------------------------------------------- driver


class _Hang(Exception):
    pass


class _time_limit:
    """Raise _Hang in the body after ``seconds`` (SIGALRM; main thread only)."""

    def __init__(self, seconds: float):
        self.seconds = seconds

    def __enter__(self):
        def fire(signum, frame):
            raise _Hang()
        self.previous = signal.signal(signal.SIGALRM, fire)
        signal.setitimer(signal.ITIMER_REAL, self.seconds)

    def __exit__(self, *exc):
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, self.previous)
        return False


OUTCOMES = ("ok", "traceback", "hang", "accepted_invalid", "refused_valid", "unnamed", "garbage")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--files", type=int, default=2600, help="scenario and experiment files (3 : 1)")
    p.add_argument("--predict", type=int, default=2600, help="predict calls, half per generator")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default="out/fuzz.json")
    a = p.parse_args(argv)
    import tempfile

    from tqdm import tqdm

    from grasping.antipodal import AntipodalGenerator
    from grasping.contact_graspnet.inference import ContactGraspNetGenerator

    rng = random.Random(a.seed)
    counts = {k: {o: 0 for o in OUTCOMES} for k in ("scenario", "experiment", "predict")}
    malformed = {k: 0 for k in counts}
    examples: dict[str, list[str]] = {}
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(dir=SCENARIOS, prefix=".fuzz-") as tmp:  # scene paths resolve beside it
        for i in tqdm(range(a.files), desc="files", unit="file"):
            case = experiment_case(rng) if i % 4 == 3 else scenario_case(rng)
            outcome, detail = run_file_case(case, Path(tmp))
            counts[case.kind][outcome] += 1
            malformed[case.kind] += not case.valid
            if outcome != "ok":
                examples.setdefault(outcome, []).append(detail)
    generators = [AntipodalGenerator(), ContactGraspNetGenerator.from_checkpoint()]
    for i in tqdm(range(a.predict), desc="predict", unit="call"):
        case = predict_case(rng)
        outcome, detail = run_predict_case(case, generators[i % 2])
        counts["predict"][outcome] += 1
        malformed["predict"] += not case.valid
        if outcome != "ok":
            examples.setdefault(outcome, []).append(detail)
    failures = sum(n for k in counts.values() for o, n in k.items() if o != "ok")
    result = {"date": time.strftime("%Y-%m-%d"), "seed": a.seed, "seconds": round(time.perf_counter() - t0, 1),
              "counts": counts, "malformed": malformed, "failures": failures,
              "examples": {k: v[:10] for k, v in examples.items()}}
    Path(a.json).parent.mkdir(parents=True, exist_ok=True)
    Path(a.json).write_text(json.dumps(result, indent=1))
    for kind, c in counts.items():
        print(f"{kind:10s} {sum(c.values())} cases ({malformed[kind]} malformed): "
              + "  ".join(f"{o} {n}" for o, n in c.items()))
    for outcome, details in examples.items():
        print(f"{outcome}: {len(details)}, e.g. {details[0]}")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
