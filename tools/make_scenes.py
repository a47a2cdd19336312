"""Generate the experiment's nine structured-clutter scenes (scenarios/scene_01..09.yaml).

The Contact-GraspNet robot study used 9 packed table-top scenes with 51 targets over
about 23 distinct objects, picked in a fixed random order. This script places each
scene's objects (a fixed list per scene, below) upright in their resting pose at
random yaws inside the workspace in front of the Panda, packed with 0.4-1.5 cm gaps (GAP)
(rejection sampling on footprint rectangles), checks in simulation that every object
settles (< 5 mm motion over 1.5 s), draws a seeded pick order, and measures with the
scene camera how much of each target is visible (at least 20%, else it resamples) (label pixels in the scene / label
pixels with the object alone). It writes the YAML files and scenarios/scenes.csv.

Usage: python tools/make_scenes.py [--seed 2021] [--scenes 1 2 ...] [--out scenarios] [--title TEXT]

The report's scenes are seed 2021 in scenarios/; the tune scenes (same object lists, new poses and pick
orders, for choosing pick-side settings off the report) are
`--seed 3031 --out scenarios/tune --title "Tune scene"`.
"""
from __future__ import annotations

import argparse
import csv
import textwrap
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator

from pickplace.objects import library_object
from pickplace.scenario import ObjectConfig, _transform, load_scenario
from pickplace.simulation import hold_initial_configuration
from pickplace.station import make_station

REPO = Path(__file__).resolve().parents[1]
SCENARIOS = REPO / "scenarios"

SCENES = [
    ["cracker_box", "tomato_soup_can", "mustard_bottle", "apple", "foam_brick"],
    ["sugar_box", "potted_meat_can", "bleach_cleanser", "banana", "mug", "lemon"],
    ["pudding_box", "baseball", "gelatin_box", "orange", "hammer", "tennis_ball"],
    ["power_drill", "bowl", "rubiks_cube", "pear", "tomato_soup_can"],
    ["cracker_box", "sugar_box", "mustard_bottle", "apple", "phillips_screwdriver", "large_clamp", "mug"],
    ["bleach_cleanser", "potted_meat_can", "banana", "orange", "foam_brick"],
    ["baseball", "gelatin_box", "power_drill", "lemon", "rubiks_cube", "tennis_ball"],
    ["pudding_box", "hammer", "bowl", "pear", "tomato_soup_can"],
    ["cracker_box", "mustard_bottle", "large_clamp", "phillips_screwdriver", "apple", "sugar_box"],
]
# Objects that do not rest in their scanned pose: (roll, pitch) in degrees and the resulting footprint
# and height order of the index extents. The pudding box lying flat is too wide for the hand: on edge.
STANDING = {"pudding_box": (90.0, 0.0)}
WORKSPACE_X = (0.40, 0.76)  # [m] in world (Panda base at the origin), centres of objects
WORKSPACE_Y = (-0.24, 0.24)
GAP = (0.004, 0.015)  # [m] between footprints
MIN_VISIBLE = 0.2  # every target must show at least this fraction of itself at the start
CENTRE_X = 0.58  # [m] centre of the packed clutter (the camera looks at x = 0.58)


def footprint(name: str) -> tuple[float, float, float]:
    """(length x, width y, height) of the object in its scene pose [m]."""
    ex, ey, ez = library_object(name).extents_m
    if name in STANDING:  # roll 90 deg about x: y and z swap
        return ex, ez, ey
    return ex, ey, ez


def corners(center, size, yaw):
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s], [s, c]])
    half = np.array(size) / 2
    return center + (np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half) @ R.T


def separated(a, b, gap) -> bool:
    """Separating-axis test of two rectangles (4x2 corners), inflated by `gap`."""
    for poly in (a, b):
        for i in range(4):
            edge = poly[(i + 1) % 4] - poly[i]
            axis = np.array([-edge[1], edge[0]]) / np.linalg.norm(edge)
            pa, pb = a @ axis, b @ axis
            if pa.max() + gap <= pb.min() or pb.max() + gap <= pa.min():
                return True
    return False


def place(names, rng, tries=20000):
    """Packed placement in a random order: each object as close to the workspace centre as the
    already placed ones allow, so that neighbours partly occlude each other from the camera."""
    placed = []
    order = list(names)
    rng.shuffle(order)
    for name in order:
        preferred = np.array([CENTRE_X, 0.0]) + rng.normal(0.0, 0.015, 2)
        size = footprint(name)[:2]
        best = None
        for _ in range(tries // len(names)):
            xy = np.array([rng.uniform(*WORKSPACE_X), rng.uniform(*WORKSPACE_Y)])
            yaw = rng.uniform(-np.pi, np.pi)
            box = corners(xy, size, yaw)
            gap = rng.uniform(*GAP)
            if all(separated(box, other[3], gap) for other in placed):
                distance = np.linalg.norm(xy - preferred)
                if best is None or distance < best[0]:
                    best = (distance, xy, yaw, box)
        if best is None:
            raise RuntimeError(f"could not place {name}")
        placed.append((name, best[1], best[2], best[3]))
    return [(n, xy, yaw) for n, xy, yaw, _ in placed]


def object_configs(placement):
    configs, counts = [], {}
    for name, xy, yaw in placement:
        counts[name] = counts.get(name, 0) + 1
        instance = name if counts[name] == 1 else f"{name}_{counts[name]}"
        roll, pitch = STANDING.get(name, (0.0, 0.0))
        position = np.array([xy[0], xy[1], 0.0005])
        if name in STANDING:
            # Rolled 90 deg about x, the scan's bounding box (origin at its bottom centre) has its
            # centre at (0, -ez/2, 0) and spans z in [-ey/2, ey/2]: put that box on the footprint.
            _, ey, ez = library_object(name).extents_m
            c, s = np.cos(yaw), np.sin(yaw)
            position += [-(-s * -ez / 2), -(c * -ez / 2), ey / 2]
        configs.append(ObjectConfig(name=instance, model=name,
                                    X_WO=_transform(position, [roll, pitch, np.degrees(yaw)])))
    return configs


def settles(scenario) -> float:
    """Largest object motion [m] over 1.5 s of simulation from the given poses."""
    station = make_station(scenario)
    simulator = Simulator(station.diagram)
    context = simulator.get_mutable_context()
    hold_initial_configuration(station, context)
    plant = station.plant
    plant_context = plant.GetMyContextFromRoot(context)
    start = {n: plant.EvalBodyPoseInWorld(plant_context, station.object_body(n)).translation() for n in station.objects}
    simulator.AdvanceTo(1.5)
    return max(np.linalg.norm(plant.EvalBodyPoseInWorld(plant_context, station.object_body(n)).translation() - p)
               for n, p in start.items())


def visible_fractions(scenario) -> dict[str, float]:
    """Per object: camera pixels of the object in the scene / pixels with the object alone."""
    def label_counts(s):
        station = make_station(s)
        context = station.diagram.CreateDefaultContext()
        hold_initial_configuration(station, context)
        labels = station.diagram.GetOutputPort(f"{s.cameras[0].config.name}.label_image").Eval(context).data
        return {n: int((labels == int(station.object_body(n).index())).sum()) for n in station.objects}

    full = label_counts(scenario)
    fractions = {}
    everything = scenario.objects
    for obj in everything:
        scenario.objects = [obj]
        alone = label_counts(scenario)[obj.name]
        fractions[obj.name] = full[obj.name] / alone if alone else 0.0
    scenario.objects = everything
    return fractions


COMMON = """\
simulation_duration: 2.0
random_seed: {seed}
plant_config:
  time_step: 0.002
  contact_model: hydroelastic_with_fallback
  discrete_contact_approximation: sap
robot:
  initial_positions: [0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]
  initial_hand_width: 0.08
table:
  size: [1.4, 1.6, 0.05]
  center_xy: [0.35, 0.0]
bin:
  X_WB:
    translation: [0.2, -0.5, 0.0]
cameras:
  - config:
      name: camera0
      width: 640
      height: 480
      focal: !FocalLength {{x: 615.0, y: 615.0}}
      center_x: 319.5
      center_y: 239.5
      z_near: 0.2
      z_far: 2.5
      clipping_near: 0.05
      clipping_far: 5.0
      rgb: true
      depth: true
      label: true
    look_at:
      eye: [1.35, 0.05, 0.52]
      target: [0.58, 0.04, 0.02]
    depth_noise:
      sigma: 0.001
      clip: 0.005
"""


def yaml_text(index, seed, configs, targets, fractions, title="Experiment scene") -> str:
    lines = [f"# {title} {index:02d}: structured clutter, generated by tools/make_scenes.py "
             f"(seed {seed}).",
             "# Robot, table and bin as in scenarios/demo.yaml; a lower tripod camera. Visible fraction of each",
             "# target from camera0 (pixels in the scene / pixels with the object alone):"]
    lines += [f"#   {c.name}: {fractions[c.name]:.2f}" for c in configs]
    lines.append(COMMON.format(seed=seed * 100 + index).rstrip())
    lines.append("objects:")
    for c in configs:
        X = c.X_WO.GetDeterministicValue()
        t = X.translation()
        rpy = np.degrees(X.rotation().ToRollPitchYaw().vector())
        lines.append(f"  - name: {c.name}\n    model: {c.model}\n"
                     f"    X_WO: {{translation: [{t[0]:.4f}, {t[1]:.4f}, {t[2]:.4f}], "
                     f"rotation: !Rpy {{deg: [{rpy[0]:.1f}, {rpy[1]:.1f}, {rpy[2]:.1f}]}}}}")
    lines.append("# Pick order (fixed, seeded).")
    lines.append("targets: [" + ", ".join(targets) + "]")
    return "\n".join(lines) + "\n"


def main(argv=None):
    parser = argparse.ArgumentParser(description=textwrap.dedent(__doc__),
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=2021)
    parser.add_argument("--scenes", type=int, nargs="*", default=list(range(1, len(SCENES) + 1)))
    parser.add_argument("--out", type=Path, default=SCENARIOS, help="folder for the YAML files and scenes.csv")
    parser.add_argument("--title", default="Experiment scene", help="first words of each file's header")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    rows = []
    for index in args.scenes:
        rng = np.random.default_rng([args.seed, index])
        for attempt in range(20):
            configs = object_configs(place(SCENES[index - 1], rng))
            scenario = load_scenario(SCENARIOS / "demo.yaml")
            scenario.objects = configs
            motion = settles(scenario)
            if motion >= 0.005:
                print(f"scene {index}: attempt {attempt} moved {motion * 1000:.1f} mm, resampling")
                continue
            fractions = visible_fractions(scenario)
            if min(fractions.values()) >= MIN_VISIBLE:
                break
            print(f"scene {index}: attempt {attempt} hides {min(fractions, key=fractions.get)}, resampling")
        else:
            raise RuntimeError(f"scene {index}: no placement settles and shows every target")
        targets = [c.name for c in configs]
        rng.shuffle(targets)
        path = args.out / f"scene_{index:02d}.yaml"
        path.write_text(yaml_text(index, args.seed, configs, targets, fractions, args.title))
        load_scenario(path)  # the file must load
        for order, name in enumerate(targets):
            rows.append({"scene": f"scene_{index:02d}", "order": order + 1, "target": name,
                         "visible_fraction": round(fractions[name], 3)})
        print(f"{path.name}: {len(configs)} objects, settles ({motion * 1000:.1f} mm), visible "
              + ", ".join(f"{n} {fractions[n]:.2f}" for n in targets))
    if set(args.scenes) == set(range(1, len(SCENES) + 1)):
        with open(args.out / "scenes.csv", "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
        occluded = sum(r["visible_fraction"] < 0.95 for r in rows)
        print(f"{len(rows)} targets, {occluded} partly occluded (visible < 95%)")


if __name__ == "__main__":
    main()
