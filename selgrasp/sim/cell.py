"""The additive-manufacturing cell in MuJoCo, built from parameters with the model-editing API (MjSpec).

World frame: z up, metres, the table top at z = 0. The printer (an Ender-3-like frame inside an enclosure;
FACTS.md section 7) stands centred on the origin with its open front facing -x, where the robot and camera
are. Parts: bed plate and carriage, four frame posts, the gantry bar across the front, two top bars, and
an enclosure's back, side and top walls.
Objects are free bodies: convex CoACD parts collide (geom group 3, hidden in renders, carrying the mass), the
original mesh is drawn (group 2, no contacts, no mass). Contact settings follow FACTS.md section 5.

    cell = build_cell(["vase"], seed=0)          # Cell: model, data, object names and body ids
    settle(cell)                                 # let them drop onto the bed and come to rest
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from ..robot.gripper import GripperModel
from ..robot.mount import HandEyeMount
from ..transforms import invert_rigid, quaternion_wxyz
from .arm import add_ur5
from .gripper import add_free_gripper
from .objects import SimObject, as_sim_object

VISUAL, COLLISION = 2, 3  # geom groups
LEAN_PARTS, LEAN_HULL = 3, 16  # convex parts per object and vertices per part in the lean (MJX) cell
# MuJoCo's soft friction lets a squeezed object creep in the pads (grasped parts turned 10-35 deg in the hand as
# the arm carried them out of the printer for seconds); its noslip solver removes that drift. Cells with the arm
# only: the free-floating trials (2 s of lift and shake, the training data's labels) ran 3.4x slower with it
NOSLIP_ITERATIONS = 10
NOSLIP_ARENA = 128 << 20  # bytes: the solver's dense matrix is (constraint rows)^2, over MuJoCo's default 14 MB


@dataclasses.dataclass(frozen=True)
class PrinterConfig:
    """Metres. bed: plate side and thickness, height of its top above the table; frame: outer x (depth),
    y (width), z (height) of the extrusion frame, post section; gantry: height of the bar's centre above the
    bed top (where the X axis stopped after the print); enclosure: inner x, y, z and wall thickness;
    bin_height: walls this high around the bed, outside its edges (a tote; 0: none); shelf_height: a shelf's
    compartment: back and side walls this high outside the bed's edges and a board over them, open towards -x
    (0: none)."""

    bed_side: float = 0.235
    bed_thickness: float = 0.008
    bed_top: float = 0.06
    frame: tuple[float, float, float] = (0.44, 0.41, 0.465)
    post: tuple[float, float] = (0.02, 0.04)
    gantry_height: float = 0.25
    enclosure: tuple[float, float, float] = (0.62, 0.60, 0.70)
    wall: float = 0.005
    bin_height: float = 0.0
    shelf_height: float = 0.0


TABLETOP = PrinterConfig(bed_side=0.6, bed_top=0.06)  # the bed as a 60 cm table slab (use with frame=False)
TOTE = PrinterConfig(bed_side=0.4, bed_top=0.06, bin_height=0.12)  # a 40 cm bin, 12 cm deep (frame=False)
SHELF = PrinterConfig(bed_side=0.4, bed_top=0.06, shelf_height=0.3)  # a 40 cm compartment, 30 cm clear (frame=False)


@dataclasses.dataclass
class Cell:
    """A compiled cell. objects: names in body order; sim_objects: the objects themselves; object_bodies:
    their body ids; rng: the placement generator (from the seed)."""

    spec: mujoco.MjSpec
    model: mujoco.MjModel
    data: mujoco.MjData
    objects: list[str]
    object_bodies: np.ndarray
    printer: PrinterConfig
    rng: np.random.Generator
    sim_objects: list[SimObject]


def _box(body, name, centre, half, rgba, friction=0.8):
    g = body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, name=name, pos=list(centre), size=list(half), rgba=rgba)
    g.friction = [friction, 0.005, 0.0001]
    return g


def _add_printer(world, p: PrinterConfig, frame: bool = True) -> None:
    metal, wall, bed = [0.25, 0.25, 0.28, 1], [0.85, 0.85, 0.82, 1], [0.1, 0.1, 0.12, 1]
    s = p.bed_side / 2
    _box(world, "bed", (0, 0, p.bed_top - p.bed_thickness / 2), (s, s, p.bed_thickness / 2), bed)
    carriage = (p.bed_top - p.bed_thickness) / 2
    _box(world, "bed_carriage", (0, 0, carriage), (0.05, 0.05, carriage), metal)
    t = p.wall / 2
    sides = {"front": ((-s - t, 0), (t, s + 2 * t)), "back": ((s + t, 0), (t, s + 2 * t)),
             "left": ((0, s + t), (s, t)), "right": ((0, -s - t), (s, t))}  # walls just outside the bed's edges

    def walls(prefix: str, height: float, names) -> None:
        for side in names:
            centre, half = sides[side]
            _box(world, f"{prefix}_{side}", (*centre, p.bed_top + height / 2), (*half, height / 2), wall)

    if p.bin_height > 0:
        walls("bin", p.bin_height, sides)
    if p.shelf_height > 0:  # open at the front, a board on top
        walls("shelf", p.shelf_height, ("back", "left", "right"))
        _box(world, "shelf_board", (t, 0, p.bed_top + p.shelf_height + t), (s + t, s + 2 * t, t), wall)
    if not frame:
        return
    fx, fy, fz = p.frame
    px, py = p.post[0] / 2, p.post[1] / 2
    for i, (x, y) in enumerate([(-fx / 2 + px, -fy / 2 + py), (-fx / 2 + px, fy / 2 - py),
                                (fx / 2 - px, -fy / 2 + py), (fx / 2 - px, fy / 2 - py)]):
        _box(world, f"post{i}", (x, y, fz / 2), (px, py, fz / 2), metal)
    gz = p.bed_top + p.gantry_height
    _box(world, "gantry", (-s + px, 0, gz), (px, fy / 2 - 2 * py, py), metal)
    for name, x in (("top_bar_front", -fx / 2 + px), ("top_bar_back", fx / 2 - px)):
        _box(world, name, (x, 0, fz - py), (px, fy / 2 - 2 * py, py), metal)
    ex, ey, ez = p.enclosure
    _box(world, "wall_back", (ex / 2 + t, 0, ez / 2), (t, ey / 2 + 2 * t, ez / 2), wall)
    _box(world, "wall_left", (0, ey / 2 + t, ez / 2), (ex / 2, t, ez / 2), wall)
    _box(world, "wall_right", (0, -ey / 2 - t, ez / 2), (ex / 2, t, ez / 2), wall)
    _box(world, "wall_top", (0, 0, ez + t), (ex / 2 + 2 * t, ey / 2 + 2 * t, t), wall)


def _add_object(spec, world, obj: SimObject, index: int, hull_vertices: int) -> None:
    name, parts = obj.name, obj.parts
    volumes = [max(trimesh.convex.convex_hull(p).volume, 1e-9) for p in parts]
    density = obj.mass / sum(volumes)
    body = world.add_body(name=f"object{index}_{name}")
    body.add_freejoint(name=f"object{index}_free")
    mesh = obj.mesh
    visual = spec.add_mesh(name=f"{name}_visual{index}")
    visual.uservert = mesh.vertices.astype(np.float32).reshape(-1).tolist()
    visual.userface = mesh.faces.astype(np.int32).reshape(-1).tolist()
    g = body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=visual.name, name=f"object{index}_visual")
    g.contype = g.conaffinity = 0
    g.group, g.density, g.rgba = VISUAL, 0.0, [0.9, 0.55, 0.15, 1]
    for k, part in enumerate(parts):
        m = spec.add_mesh(name=f"{name}_part{index}_{k}")
        m.uservert = part.astype(np.float32).reshape(-1).tolist()
        m.maxhullvert = hull_vertices
        c = body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname=m.name, name=f"object{index}_part{k}")
        c.group, c.density, c.rgba = COLLISION, density, [0.2, 0.6, 0.9, 0.5]
        c.friction = [0.8, 0.005, 0.002]  # with rolling resistance: round parts do not roll on forever
        c.condim = 6


def default_robot_base() -> np.ndarray:
    """T_world_base of the UR5's DH base frame: on the table 0.8 m in front of the printer, turned by pi so
    the arm's working side (-x of the DH base) faces the printer's open front."""
    T = np.eye(4)
    T[:3, :3] = np.diag([-1.0, -1.0, 1.0])
    T[:3, 3] = (-0.80, 0.0, 0.0)
    return T


def build_cell(objects=("vase",), printer: PrinterConfig | None = None, seed: int = 0,
               free_gripper: GripperModel | None = None, arm_gripper: GripperModel | None = None,
               T_world_base: np.ndarray | None = None, mount: HandEyeMount | None = None, lean: bool = False,
               frame: bool = True) -> Cell:
    """Compile a cell with ``objects`` (names of ``selgrasp.sim.objects.OBJECTS`` or ``SimObject``), each
    resting above the bed at a random pose drawn from ``seed``; call ``settle`` to drop them.
    ``free_gripper``: also add that gripper free-floating (``selgrasp.sim.gripper``), parked above the
    printer. ``arm_gripper``: add the UR5 (``selgrasp.sim.arm``) at ``T_world_base`` (default
    ``default_robot_base()``) carrying that gripper and the camera through ``mount`` (default
    ``HandEyeMount()``), with MuJoCo's noslip solver on (``NOSLIP_ITERATIONS``). ``lean``: the cell for MJX
    (which compiles every possible contact pair into its step): no printer frame or enclosure (the bed
    stays), each object's convex parts merged into ``LEAN_PARTS`` (``SimObject.merged``) of at most
    ``LEAN_HULL`` vertices (else 64, FACTS.md), the hand's boxes as box geoms. ``frame``: False leaves out
    the printer's frame and enclosure (bed only; the training-data cell, seen from every side)."""
    printer = printer or PrinterConfig()
    spec = mujoco.MjSpec()
    spec.modelname = "selgrasp_cell"
    spec.compiler.degree = False  # angles (joint ranges) in radians, as everywhere in selgrasp
    spec.option.timestep = 0.002
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0
    if arm_gripper is not None:
        spec.option.noslip_iterations, spec.memory = NOSLIP_ITERATIONS, NOSLIP_ARENA
    spec.visual.global_.offwidth, spec.visual.global_.offheight = 1280, 720
    world = spec.worldbody
    world.add_light(pos=[-0.6, 0.0, 1.2], dir=[0.5, 0.0, -1.0], diffuse=[0.8, 0.8, 0.8], castshadow=False)
    world.add_light(pos=[-0.3, 0.4, 0.9], dir=[0.3, -0.4, -1.0], diffuse=[0.4, 0.4, 0.4], castshadow=False)
    floor = world.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, name="table", size=[2, 2, 0.1])
    floor.rgba = [0.55, 0.5, 0.45, 1]
    _add_printer(world, printer, frame=frame and not lean)
    camera = world.add_camera(name="sensor")  # moved and given intrinsics by selgrasp.sim.camera.render
    camera.sensor_size, camera.resolution, camera.focal_length = [0.64, 0.48], [640, 480], [0.6164, 0.6162]
    items = [as_sim_object(o) for o in objects]
    for i, obj in enumerate(items):
        _add_object(spec, world, obj.merged(LEAN_PARTS) if lean else obj, i, LEAN_HULL if lean else 64)
    if free_gripper is not None:
        add_free_gripper(spec, free_gripper, boxes=lean)
    if arm_gripper is not None:
        add_ur5(spec, default_robot_base() if T_world_base is None else T_world_base, arm_gripper,
                mount or HandEyeMount())
    model = spec.compile()
    data = mujoco.MjData(model)
    bodies = np.array([model.body(f"object{i}_{o.name}").id for i, o in enumerate(items)])
    cell = Cell(spec, model, data, [o.name for o in items], bodies, printer, np.random.default_rng(seed), items)
    if free_gripper is not None:
        park = np.eye(4)
        park[:3, 3] = (-0.6, 0.0, 1.0)
        set_gripper_pose(cell, park)
    _place_randomly(cell)
    return cell


def set_gripper_pose(cell: Cell, T_world_grasp: np.ndarray) -> None:
    """Teleport the free gripper (body and its mocap target) to ``T_world_grasp`` (grasp frame), at rest."""
    m, d = cell.model, cell.data
    quat = quaternion_wxyz(T_world_grasp[:3, :3])
    body = m.body("gripper")
    adr, dof = m.jnt_qposadr[body.jntadr[0]], m.jnt_dofadr[body.jntadr[0]]
    d.qpos[adr:adr + 3], d.qpos[adr + 3:adr + 7] = T_world_grasp[:3, 3], quat
    d.qvel[dof:dof + 6] = 0.0
    mocap = m.body_mocapid[m.body("gripper_target").id]
    d.mocap_pos[mocap], d.mocap_quat[mocap] = T_world_grasp[:3, 3], quat


def place_object(cell: Cell, index: int, xy, yaw: float, base: float | None = None) -> None:
    """Put object ``index`` as printed (its mesh rests on z = 0) with its footprint centred on ``xy`` (world,
    m), turned by ``yaw`` rad, its lowest point 5 mm above ``base`` (default: the bed top)."""
    m, d = cell.model, cell.data
    adr = m.jnt_qposadr[m.body_jntadr[cell.object_bodies[index]]]
    R = Rotation.from_euler("z", yaw)
    v = cell.sim_objects[index].mesh.vertices @ R.as_matrix().T
    low, high = v.min(axis=0), v.max(axis=0)
    base = cell.printer.bed_top if base is None else base
    d.qpos[adr:adr + 3] = (*(np.asarray(xy) - (low[:2] + high[:2]) / 2), base + 0.005 - low[2])
    d.qpos[adr + 3:adr + 7] = quaternion_wxyz(R.as_matrix())
    d.qvel[m.jnt_dofadr[m.body_jntadr[cell.object_bodies[index]]]:][:6] = 0.0
    mujoco.mj_forward(m, d)


def _place_randomly(cell: Cell, margin: float = 0.01, tries: int = 200) -> None:
    """Each object at a random yaw and a random place on the bed where its footprint (bounding box) overlaps
    no other; where none is found, it is dropped from above the others instead (a crowded bed can then push
    one off: keep to 1-3 objects)."""
    p = cell.printer
    taken: list[np.ndarray] = []  # (2, 2) footprint boxes
    stack = p.bed_top
    for index, obj in enumerate(cell.sim_objects):
        yaw = cell.rng.uniform(0, 2 * np.pi)
        v = obj.mesh.vertices @ Rotation.from_euler("z", yaw).as_matrix().T
        size = np.ptp(v[:, :2], axis=0)
        room = np.maximum(p.bed_side / 2 - margin - size / 2, 0.0)
        for _ in range(tries):
            centre = cell.rng.uniform(-1, 1, 2) * room
            box = np.stack([centre - size / 2, centre + size / 2])
            if all(np.any(box[0] > t[1]) or np.any(box[1] < t[0]) for t in taken):
                base = p.bed_top
                break
        else:
            base = stack
        taken.append(box)
        stack = max(stack, base + np.ptp(v[:, 2]) + 0.01)
        place_object(cell, index, centre, yaw, base)


def settle(cell: Cell, max_seconds: float = 4.0, speed: float = 0.002) -> bool:
    """Step until every object is at rest (linear speed below ``speed`` m/s and angular below 10 x that in
    rad/s, checked every 0.1 s of simulated time) or ``max_seconds`` have passed; True when at rest."""
    m, d = cell.model, cell.data
    check = int(round(0.1 / m.opt.timestep))
    at_rest = False
    for _ in range(int(round(max_seconds / 0.1))):
        for _ in range(check):
            mujoco.mj_step(m, d)
        velocity = np.array([d.qvel[m.jnt_dofadr[m.body_jntadr[b]]:][:6] for b in cell.object_bodies])
        at_rest = bool(np.all(np.linalg.norm(velocity[:, :3], axis=1) < speed)
                       and np.all(np.linalg.norm(velocity[:, 3:], axis=1) < 10 * speed))
        if at_rest:
            break
    mujoco.mj_forward(m, d)  # poses (xpos, xmat) of the final state, not of the step before it
    return at_rest


FRAME_PARTS = ("post0", "post1", "post2", "post3", "gantry", "top_bar_front", "top_bar_back")


def frame_points(cell: Cell, spacing: float = 0.005) -> np.ndarray:
    """``(M, 3)`` world points (m) on the surfaces of the printer's frame (posts, gantry, top bars; its CAD
    model, as a robot cell knows it), a grid of at most ``spacing`` m on every face."""
    m, points = cell.model, []
    for name in FRAME_PARTS:
        g = m.geom(name)
        half = m.geom_size[g.id]
        for axis in range(3):
            u, v = [a for a in range(3) if a != axis]
            nu, nv = (int(np.ceil(2 * half[a] / spacing)) + 1 for a in (u, v))
            grid = np.stack(np.meshgrid(np.linspace(-half[u], half[u], nu), np.linspace(-half[v], half[v], nv)),
                            -1).reshape(-1, 2)
            for sign in (-1.0, 1.0):
                face = np.zeros((len(grid), 3))
                face[:, [u, v]], face[:, axis] = grid, sign * half[axis]
                points.append(face @ cell.data.geom_xmat[g.id].reshape(3, 3).T + cell.data.geom_xpos[g.id])
    return np.concatenate(points)


def object_poses(cell: Cell) -> np.ndarray:
    """``(K, 4, 4)`` T_world_object of every object (the mesh frame: the OBJ file's coordinates)."""
    T = np.tile(np.eye(4), (len(cell.object_bodies), 1, 1))
    T[:, :3, :3] = cell.data.xmat[cell.object_bodies].reshape(-1, 3, 3)
    T[:, :3, 3] = cell.data.xpos[cell.object_bodies]
    return T


def object_in_hand(cell: Cell, index: int = 0) -> np.ndarray:
    """``(4, 4)`` T_hand_object: object ``index`` in the frame of the hand (body "gripper", free or on the
    arm)."""
    hand = cell.model.body("gripper").id
    T_hand = np.eye(4)
    T_hand[:3, :3], T_hand[:3, 3] = cell.data.xmat[hand].reshape(3, 3), cell.data.xpos[hand]
    return invert_rigid(T_hand) @ object_poses(cell)[index]


def in_hand_motion(before: np.ndarray, after: np.ndarray) -> tuple[float, float]:
    """How far an object moved in the hand between two ``object_in_hand`` poses: (slip m, tilt rad), what
    ``outcomes.verdict`` judges."""
    tilt = np.arccos(np.clip((np.trace(before[:3, :3].T @ after[:3, :3]) - 1) / 2, -1.0, 1.0))
    return float(np.linalg.norm(after[:3, 3] - before[:3, 3])), float(tilt)
