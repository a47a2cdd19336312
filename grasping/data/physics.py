"""Physics check of grasps in Drake: the Panda hand closes on the object, then the object is pulled in
several directions; success = still held.

Rig (one diagram per object, reused for all its grasps): the simulator's hand
(``models/franka_description/urdf/panda_hand.urdf``: box collision geometry, compliant-hydroelastic pads)
welded to the world at G = W -- the stiff limit of the free-floating PD-held hand of drake_notes.md --
with the station's finger controller (PD 2000 N/m, 40 N s/m, effort limit 40 N per finger, fingers
coupled). The object is a free body at X_WO = X_OG^-1 made of rigid-hydroelastic convex pieces (convex
parts as their hulls, the other parts decomposed by coacd), friction 0.8 / 0.7 like the simulator's
objects, density 400 kg/m^3. Plant gravity is off; the pull is an external force m g on the object's
centre of mass. SAP, 2 ms step (halved where the solver diverges: :func:`simulate_stable`).

Phases: open at ``opening`` (0.1 s), close (0.5 s), then a pull of 1 g along each of +-x_G, +-y_G, +-z_G
(0.25 s each, in that order, starting with -z_G: out of the hand). Held = still in the gripper after all six
pulls (the paper's criterion, "the object is still in the gripper after grasping and a shaking motion"):
the object touches both fingers at the end of every pull. Firm = held, and its centre of mass moved less
than ``HOLD_TOLERANCE`` (2 cm) in the hand frame since the end of the closing phase (a stricter measure: an
object that slides or turns between the pads under a pull is held, not firm).
"""

from __future__ import annotations

import functools
import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from grasping.data.annotate import (
    DEFAULT_CACHE,
    Annotation,
    MeshQuery,
    annotation_path,
    cached_object,
    hand_collision,
)
from grasping.data.objects import ProceduralObject, object_id

log = logging.getLogger(__name__)
REPO = Path(__file__).resolve().parents[2]
HAND_URDF = REPO / "models" / "franka_description" / "urdf" / "panda_hand.urdf"
DENSITY = 400.0
MU_STATIC, MU_DYNAMIC = 0.8, 0.7
FINGER_KP, FINGER_KD, FINGER_FORCE = 2000.0, 40.0, 40.0
TIME_STEP = 0.002
PULL_DIRECTIONS_G = np.array([[0, 0, -1], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1]], float)
HOLD_TOLERANCE = 0.02


def convex_pieces(obj: ProceduralObject, max_hulls: int = 12) -> list[np.ndarray]:
    """Vertex arrays of convex pieces covering the object (hulls of convex parts, coacd for the others)."""
    import trimesh

    pieces = []
    for part in obj.parts:
        hull = part.convex_hull
        if part.volume >= 0.97 * hull.volume:
            pieces.append(np.asarray(hull.vertices))
            continue
        import coacd

        coacd.set_log_level("error")
        parts = coacd.run_coacd(coacd.Mesh(part.vertices, part.faces), threshold=0.05, max_convex_hull=max_hulls,
                                preprocess_resolution=30, mcts_iterations=60, resolution=800, seed=0)
        for v, f in parts:
            pieces.append(np.asarray(trimesh.Trimesh(v, f).convex_hull.vertices))
    return pieces


def _obj_text(vertices: np.ndarray) -> str:
    import trimesh

    hull = trimesh.Trimesh(vertices).convex_hull
    lines = [f"v {x:.7f} {y:.7f} {z:.7f}" for x, y, z in hull.vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in hull.faces]
    return "\n".join(lines) + "\n"


@dataclass
class GraspRig:
    simulator: object
    plant: object
    diagram: object
    body: object
    mass: float
    com_O: np.ndarray
    hand_instance: object
    finger_geometries: tuple  # (left, right): frozensets of the fingers' collision GeometryIds
    object_geometries: frozenset  # the object's collision GeometryIds


def _geometry_ids(plant, body) -> frozenset:
    return frozenset(plant.GetCollisionGeometriesForBody(body))


def build_rig(obj: ProceduralObject, time_step: float = TIME_STEP) -> GraspRig:
    """The rig of one object (module docstring), simulated with a discrete ``time_step`` (s)."""
    from pydrake.common import MemoryFile
    from pydrake.geometry import (  # noqa: F401
        AddCompliantHydroelasticProperties,
        AddContactMaterial,
        AddRigidHydroelasticProperties,
        Convex,
        InMemoryMesh,
        ProximityProperties,
    )
    from pydrake.math import RigidTransform
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlantConfig
    from pydrake.multibody.tree import PdControllerGains, RotationalInertia, SpatialInertia
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(
        time_step=time_step, contact_model="hydroelastic_with_fallback", discrete_contact_approximation="sap"),
        builder)
    parser = Parser(plant)
    pm = parser.package_map()
    if pm.Contains("drake_models"):
        pm.Remove("drake_models")
    pm.Add("drake_models", str(REPO / "models"))
    (hand,) = parser.AddModels(str(HAND_URDF))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("panda_hand", hand), RigidTransform())
    right, left = plant.GetJointByName("panda_finger_joint1", hand), plant.GetJointByName("panda_finger_joint2", hand)
    from pydrake.multibody.tree import JointActuatorIndex

    for i in range(plant.num_actuators()):
        act = plant.get_joint_actuator(JointActuatorIndex(i))
        act.set_controller_gains(PdControllerGains(p=FINGER_KP, d=FINGER_KD))
        act.set_effort_limit(FINGER_FORCE)
    plant.AddCouplerConstraint(right, left, -1.0, 0.0)

    mesh = obj.mesh
    mass = float(np.clip(DENSITY * obj.volume, 0.02, 1.5))
    com = np.asarray(mesh.center_mass) if mesh.is_volume else mesh.centroid
    inertia = np.asarray(mesh.moment_inertia) * (mass / max(mesh.mass, 1e-12))
    I_Bcm = RotationalInertia(inertia[0, 0], inertia[1, 1], inertia[2, 2], inertia[0, 1], inertia[0, 2],
                              inertia[1, 2])
    instance = plant.AddModelInstance("object")
    body = plant.AddRigidBody("object", instance, SpatialInertia.MakeFromCentralInertia(mass, com, I_Bcm))
    for k, verts in enumerate(convex_pieces(obj)):
        props = ProximityProperties()
        AddContactMaterial(dissipation=3.0, friction=CoulombFriction(MU_STATIC, MU_DYNAMIC), properties=props)
        AddRigidHydroelasticProperties(0.005, props)
        shape = Convex(InMemoryMesh(mesh_file=MemoryFile(_obj_text(verts), ".obj", f"piece{k}.obj")))
        plant.RegisterCollisionGeometry(body, RigidTransform(), shape, f"piece{k}", props)
    plant.mutable_gravity_field().set_gravity_vector([0.0, 0.0, 0.0])
    plant.Finalize()
    diagram = builder.Build()
    simulator = Simulator(diagram)
    fingers = tuple(_geometry_ids(plant, plant.GetBodyByName(name, hand))
                    for name in ("panda_leftfinger", "panda_rightfinger"))
    return GraspRig(simulator, plant, diagram, body, mass, com, hand, fingers, _geometry_ids(plant, body))


def touches_both_fingers(rig: GraspRig, plant_context) -> bool:
    """Whether the object is in contact with both fingers in this state (hydroelastic or point contact)."""
    results = rig.plant.get_contact_results_output_port().Eval(plant_context)
    pairs = []
    for i in range(results.num_hydroelastic_contacts()):
        surface = results.hydroelastic_contact_info(i).contact_surface()
        pairs.append((surface.id_M(), surface.id_N()))
    for i in range(results.num_point_pair_contacts()):
        info = results.point_pair_contact_info(i)
        pairs.append((info.point_pair().id_A, info.point_pair().id_B))
    obj = rig.object_geometries
    touched = set()
    for a, b in pairs:
        other = b if a in obj else a if b in obj else None
        if other is None:
            continue
        touched.update(j for j, ids in enumerate(rig.finger_geometries) if other in ids)
    return touched == {0, 1}


def simulate_grasp(rig: GraspRig, X_OG: np.ndarray, opening: float) -> dict:
    """Run the phases for one grasp; returns {"held": bool, "firm": bool, "displacement": the largest of the
    centre of mass from its place after closing, m, "final_opening": m}."""
    from pydrake.math import RigidTransform
    from pydrake.multibody.math import SpatialForce
    from pydrake.multibody.plant import ExternallyAppliedSpatialForce

    plant, sim = rig.plant, rig.simulator
    context = sim.get_mutable_context()
    context.SetTime(0.0)
    plant_context = plant.GetMyMutableContextFromRoot(context)
    right = plant.GetJointByName("panda_finger_joint1", rig.hand_instance)
    left = plant.GetJointByName("panda_finger_joint2", rig.hand_instance)
    q = opening / 2
    right.set_translation(plant_context, -q)
    left.set_translation(plant_context, q)
    right.set_translation_rate(plant_context, 0.0)
    left.set_translation_rate(plant_context, 0.0)
    X_WO = np.linalg.inv(np.asarray(X_OG, dtype=np.float64))
    plant.SetFreeBodyPose(plant_context, rig.body, RigidTransform(X_WO))
    plant.SetFreeBodySpatialVelocity(plant_context, rig.body, _zero_velocity())
    desired = plant.get_desired_state_input_port(rig.hand_instance)
    force_port = plant.get_applied_spatial_force_input_port()

    def set_targets(q_target):
        # actuator order follows the URDF transmissions: motor1 -> joint1 (right), motor2 -> joint2 (left)
        desired.FixValue(plant_context, np.array([-q_target, q_target, 0.0, 0.0]))

    def set_pull(direction):
        f = ExternallyAppliedSpatialForce()
        f.body_index = rig.body.index()
        f.p_BoBq_B = rig.com_O
        f.F_Bq_W = SpatialForce(np.zeros(3), rig.mass * 9.81 * np.asarray(direction, float))
        force_port.FixValue(plant_context, [f])

    set_pull(np.zeros(3))
    set_targets(q)
    sim.Initialize()
    t = 0.1
    sim.AdvanceTo(t)
    set_targets(-0.01)  # squeeze: the effort limit caps the force
    t += 0.5
    sim.AdvanceTo(t)
    p0 = _com_W(plant, plant_context, rig)
    held = True
    disp = 0.0
    for d in PULL_DIRECTIONS_G:
        set_pull(d)
        t += 0.25
        sim.AdvanceTo(t)
        disp = max(disp, float(np.linalg.norm(_com_W(plant, plant_context, rig) - p0)))
        if not touches_both_fingers(rig, plant_context):
            held = False  # out of the gripper: gravity is off and nothing brings it back
            break
    # (contact, not the final opening: a 2-3 mm cup wall squeezes the compliant pads to ~1 mm)
    final_opening = float(left.get_translation(plant_context) - right.get_translation(plant_context))
    return {"held": bool(held), "firm": bool(held and disp < HOLD_TOLERANCE), "displacement": disp,
            "final_opening": final_opening}


def _zero_velocity():
    from pydrake.multibody.math import SpatialVelocity

    return SpatialVelocity(np.zeros(3), np.zeros(3))


def _com_W(plant, plant_context, rig) -> np.ndarray:
    X = plant.EvalBodyPoseInWorld(plant_context, rig.body)
    return X.multiply(rig.com_O)


@functools.lru_cache(maxsize=16)
def _rig_for(oid: str, cache: str, time_step: float = TIME_STEP) -> GraspRig:
    """The rig of one object, kept for the 16 last: an evaluation checks each row's top-1 of every visible object of
    a scene (up to 12) in turn, and a rig costs a convex decomposition (seconds for a household scan)."""
    return build_rig(cached_object(oid, cache), time_step)


STEP_HALVINGS = 2
"""Where the 2 ms step diverges, the grasp is simulated again at half the step, at most this many times."""


def simulate_stable(oid: str, X_OG: np.ndarray, opening: float, cache: str | Path = DEFAULT_CACHE) -> dict:
    """:func:`simulate_grasp` on the object's rig, again at half the time step where the discrete solver's state
    turns non-finite (seen with the 20 g scissors scan closing at 40 N: at 1 ms the same grasp simulates and
    slips out). The result also names the ``time_step`` (s) that ran; ``diverged`` is True, and the grasp not
    held, where every step up to ``STEP_HALVINGS`` halvings diverged."""
    step = TIME_STEP
    for _ in range(STEP_HALVINGS + 1):
        try:
            return {**simulate_grasp(_rig_for(oid, str(cache), step), X_OG, opening), "time_step": step,
                    "diverged": False}
        except RuntimeError as e:
            if "non-finite" not in str(e):
                raise
            step /= 2
    log.warning("physics check of %s: the simulation diverged at every time step down to %g s; counted as "
                "not held", oid, 2 * step)
    return {"held": False, "firm": False, "displacement": float("nan"), "final_opening": float("nan"),
            "time_step": 2 * step, "diverged": True}


def check_grasps(oid: str, X_OG: np.ndarray, openings: np.ndarray, cache: str | Path = DEFAULT_CACHE) -> list[dict]:
    """Physics results for several grasps of one object (procedural, or a mesh imported into ``cache``):
    :func:`simulate_stable` of each."""
    return [simulate_stable(oid, X, float(o), cache) for X, o in zip(X_OG, openings, strict=True)]


def _agreement_task(args):
    oid, cache, n, seed = args
    t0 = time.perf_counter()
    ann = Annotation.load(annotation_path(oid, cache))
    rng = np.random.default_rng([seed, int(oid.split("-")[1])])
    pos = np.flatnonzero(ann.positive)
    # negatives that only the friction test rejects: the hand clears the object there
    neg = np.flatnonzero(ann.contacts_ok & ~ann.friction_ok)
    if len(neg):
        neg = rng.choice(neg, min(len(neg), 40 * n), replace=False)
        query = MeshQuery.from_object(cached_object(oid, cache))
        neg = neg[~hand_collision(query.surface_points, ann.X[neg].astype(np.float64), ann.openings[neg])]
    chosen_pos = rng.choice(pos, min(n, len(pos)), replace=False) if len(pos) else np.zeros(0, int)
    chosen_neg = rng.choice(neg, min(n, len(neg)), replace=False) if len(neg) else np.zeros(0, int)
    idx = np.concatenate([chosen_pos, chosen_neg]).astype(np.int64)
    t_build = time.perf_counter()
    res = check_grasps(oid, ann.X[idx].astype(np.float64), ann.openings[idx], cache) if len(idx) else []
    t_sim = time.perf_counter() - t_build
    return [{"object": oid, "index": int(i), "label": bool(ann.positive[i]), "held": r["held"], "firm": r["firm"],
             "displacement": r["displacement"], "final_opening": r["final_opening"],
             "seconds_per_grasp": t_sim / max(1, len(idx)), "setup_seconds": t_build - t0}
            for i, r in zip(idx, res, strict=True)]


def agreement_study(split: str, n_objects: int, n_per_class: int, cache=DEFAULT_CACHE, seed: int = 0,
                    executor: str = "local", workers: int = 1, address=None, out: Path | None = None) -> dict:
    """Physics check of ``n_per_class`` analytic positives and negatives on each of the first objects of a
    split; returns (and writes to ``out``) the agreement of the analytic label with physics."""
    from tqdm import tqdm

    from grasping.parallel import map_tasks

    ids = [object_id(split, i) for i in range(n_objects)]
    ids = [o for o in ids if annotation_path(o, cache).is_file()]
    records = []
    tasks = [(o, str(cache), n_per_class, seed) for o in ids]
    for _, r in tqdm(map_tasks(_agreement_task, tasks, executor, workers, address=address), total=len(tasks),
                     desc="physics"):
        records.extend(r)
    summary = summarize_agreement(records)
    if out is not None:
        out = Path(out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps({**summary, "records": records}, indent=1))
    return {**summary, "records": records}


def summarize_agreement(records: list[dict]) -> dict:
    lab = np.array([r["label"] for r in records], bool)
    held = np.array([r["held"] for r in records], bool)
    spg = np.array([r["seconds_per_grasp"] for r in records]) if records else np.zeros(0)
    return {
        "n_grasps": int(len(records)), "n_objects": len({r["object"] for r in records}),
        "agreement": float((lab == held).mean()) if len(lab) else float("nan"),
        "held_given_positive": float(held[lab].mean()) if lab.any() else float("nan"),
        "held_given_negative": float(held[~lab].mean()) if (~lab).any() else float("nan"),
        "firm_given_positive": float(np.mean([r["firm"] for r, x in zip(records, lab) if x]))
        if lab.any() and all("firm" in r for r in records) else None,
        "n_positive": int(lab.sum()), "n_negative": int((~lab).sum()),
        "seconds_per_grasp": float(spg.mean()) if len(spg) else float("nan"),
        "friction_label": 0.5, "finger_force_N": FINGER_FORCE,
    }
