"""A synthetic RGB-D scene made by ray casting: a box and a cylinder on a table, seen by the wrist camera.

The arm stands at ``EXAMPLE_JOINTS``; the camera pose follows from UR5 forward kinematics and the default
hand-eye mount, and the objects stand where the optical axis meets the table (z = 0 in the base frame). Depth
gets the D435 stereo noise model (RMS z^2 * 0.08 / (fx * 0.05), FACTS.md section 4) and 1 mm quantisation.
``write_example`` writes the files ``selgrasp plan`` reads; the package ships one such scene in
``selgrasp/assets/example`` (``selgrasp example --out DIR`` makes it again, identically for a seed).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import open3d as o3d
import trimesh
from PIL import Image

from ..config import CollisionConfig, PipelineConfig
from ..robot import ur5
from ..robot.mount import HandEyeMount

EXAMPLE_JOINTS = (0.0, -1.5, 1.1, -0.7, -np.pi / 2, 0.0)  # rad: the camera looks down at about 40 degrees
D435_COLOUR_640 = dict(fx=616.4, fy=616.2, cx=310.3, cy=236.6)  # FACTS.md section 4
COLOURS = {"table": (150, 140, 130), "box": (40, 90, 200), "cylinder": (210, 60, 40)}


def _objects(centre: np.ndarray) -> dict[str, trimesh.Trimesh]:
    cylinder = trimesh.creation.cylinder(radius=0.025, height=0.09, sections=64)
    cylinder.apply_translation(centre + [0.0, 0.0, 0.045])
    box = trimesh.creation.box((0.05, 0.08, 0.06))
    box.apply_translation(centre + [0.06, 0.14, 0.03])
    table = trimesh.creation.box((1.2, 1.2, 0.02))
    table.apply_translation(centre * [1, 1, 0] + [0.0, 0.0, -0.01])
    return {"table": table, "box": box, "cylinder": cylinder}


def render(joints=EXAMPLE_JOINTS, size=(480, 640), intrinsics=None, seed: int = 0, noise: bool = True) -> dict:
    """Render the scene. size = (H, W) pixels; intrinsics: dict fx, fy, cx, cy (default: the D435 colour
    camera at 640x480, scaled to ``size``). Returns rgb (H, W, 3) uint8, depth (H, W) float32 metres, K (3, 3),
    masks {name: (H, W) bool}, T_base_camera (4, 4), joints (6,) and the meshes in the base frame."""
    H, W = size
    k = intrinsics or {key: v * W / 640 for key, v in D435_COLOUR_640.items()}
    K = np.array([[k["fx"], 0, k["cx"]], [0, k["fy"], k["cy"]], [0, 0, 1]])
    T_base_camera = np.asarray(ur5.fk(np.asarray(joints, np.float64)), np.float64) @ HandEyeMount().T_flange_camera
    origin, axis = T_base_camera[:3, 3], T_base_camera[:3, 2]
    centre = origin - origin[2] / axis[2] * axis  # optical axis meets z = 0
    meshes = _objects(centre * [1, 1, 0])
    scene = o3d.t.geometry.RaycastingScene()
    ids = {name: scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(
        o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(m.vertices), o3d.utility.Vector3iVector(m.faces))))
        for name, m in meshes.items()}
    v, u = np.mgrid[0:H, 0:W].astype(np.float64)
    rays_camera = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)
    rays_base = rays_camera @ T_base_camera[:3, :3].T  # camera z component 1: t_hit is the depth
    rays = np.concatenate([np.broadcast_to(origin, rays_base.shape), rays_base], axis=-1).astype(np.float32)
    hit = scene.cast_rays(o3d.core.Tensor(rays))
    depth = hit["t_hit"].numpy().astype(np.float64)
    geometry = hit["geometry_ids"].numpy()
    normals = hit["primitive_normals"].numpy().astype(np.float64)
    depth[~np.isfinite(depth)] = 0.0
    rng = np.random.default_rng(seed)
    if noise:
        rms = depth**2 * 0.08 / (K[0, 0] * 0.050)
        depth = np.where(depth > 0, depth + rng.normal(size=depth.shape) * rms, 0.0)
        depth = np.round(depth * 1000.0) / 1000.0
    light = np.array([0.3, -0.2, 1.0]) / np.linalg.norm([0.3, -0.2, 1.0])
    shade = 0.35 + 0.65 * np.abs(normals @ light)
    rgb = np.zeros((H, W, 3))
    masks = {}
    for name, gid in ids.items():
        masks[name] = geometry == gid
        rgb[masks[name]] = np.asarray(COLOURS[name]) * shade[masks[name], None]
    rgb = np.clip(rgb, 0, 255).astype(np.uint8)
    return dict(rgb=rgb, depth=depth.astype(np.float32), K=K, masks=masks, T_base_camera=T_base_camera,
                joints=np.asarray(joints, np.float64), meshes=meshes)


def write_example(out_dir, target: str = "cylinder", size=(480, 640), seed: int = 0) -> dict[str, Path]:
    """Write rgb.png, depth.png (uint16, depth_scale 1000), mask.png, intrinsics.json, joints.json,
    camera_pose.json and config.yaml (the table as the collision plane, base frame) into ``out_dir``;
    returns their paths by name."""
    scene = render(size=size, seed=seed)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {name: out / f for name, f in [("rgb", "rgb.png"), ("depth", "depth.png"), ("mask", "mask.png"),
                                           ("intrinsics", "intrinsics.json"), ("joints", "joints.json"),
                                           ("camera_pose", "camera_pose.json"), ("config", "config.yaml")]}
    Image.fromarray(scene["rgb"]).save(paths["rgb"])
    Image.fromarray(np.round(scene["depth"] * 1000.0).astype(np.uint16)).save(paths["depth"])
    Image.fromarray((scene["masks"][target] * 255).astype(np.uint8)).save(paths["mask"])
    paths["intrinsics"].write_text(json.dumps({"K": scene["K"].tolist()}, indent=1))
    paths["joints"].write_text(json.dumps({"q": scene["joints"].tolist()}))
    paths["camera_pose"].write_text(json.dumps({"T_base_camera": scene["T_base_camera"].tolist()}, indent=1))
    config = PipelineConfig(collision=CollisionConfig(plane=(0.0, 0.0, 1.0, 0.0), plane_frame="base"))
    config.to_yaml(paths["config"])
    return paths
