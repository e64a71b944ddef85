"""A client for ``selgrasp serve`` (standard library and NumPy only: a robot program needs neither JAX nor a
web framework to call the planner).

    from selgrasp.client import Client
    plan = Client("http://127.0.0.1:8765").plan("colour.png", "depth.png", "K.json", 1000, mask="mask.png",
                                                joints=[0, -1.5, 1.1, -0.7, -1.57, 0])
    plan["chosen"]["T_base_grasp"], plan["trajectory"]["q"]

``selgrasp plan --server URL`` sends its files through it and writes ``summary.json`` (the whole response),
``grasps.npz`` and ``trajectory.csv`` as the local plan does (no clouds, pictures or report.html).
"""

from __future__ import annotations

import base64
import io
import json
import sys
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np

from .errors import UsageError
from .files import write_grasps, write_trajectory
from .outputs import OutputFolder


class ServerError(RuntimeError):
    """The server's answer to a request it did not plan: ``status`` (400 bad input, 429 busy, 504 cut at
    the time limit, 500) and its ``message``."""

    def __init__(self, status: int, message: str):
        super().__init__(f"{status}: {message}")
        self.status, self.message = status, message


class Client:
    """Talks to one ``selgrasp serve`` at ``url``; ``timeout``: seconds to wait for an answer."""

    def __init__(self, url: str = "http://127.0.0.1:8765", timeout: float = 120.0):
        self.url, self.timeout = url.rstrip("/"), timeout

    def health(self) -> dict:
        return self._request("GET", "/health")

    def config(self) -> dict:
        return self._request("GET", "/config")

    def plan(self, rgb, depth, intrinsics, depth_scale: float, *, mask=None, target_pixel=None, target=None,
             joints=None, camera_pose=None, plane=None, seed: int | None = None, generator: str | None = None,
             config: dict | None = None, grasps: str = "survivors", time_limit_s: float | None = None) -> dict:
        """The plan of one capture (``selgrasp.serve``'s response). ``rgb``, ``depth``, ``mask``: file paths
        or arrays ((H, W, 3) uint8; (H, W) uint16 in units of ``depth_scale`` or float metres with
        ``depth_scale`` 1; (H, W) bool); ``intrinsics``: a JSON file, a mapping or a (3, 3) K; one of ``mask``,
        ``target_pixel`` ((u, v) or "u,v") or ``target`` (a class name); ``joints`` (6,) rad or ``camera_pose`` (4, 4);
        ``plane``, ``seed``, ``generator``, ``config`` (PipelineConfig fields), ``grasps`` ("survivors" or
        "all"), ``time_limit_s`` (s, tighter than the server's) as the server documents them. Raises
        ``ServerError`` when it does not plan."""
        fields = {"rgb": _encoded(rgb, "rgb"), "depth": _encoded(depth, "depth"), "depth_scale": float(depth_scale),
                  "intrinsics": _intrinsics(intrinsics), "grasps": grasps}
        optional = {"mask": None if mask is None else _encoded(mask, "mask"), "target": target, "seed": seed,
                    "target_pixel": _pixel(target_pixel),
                    "joints": _listed(joints), "camera_pose": _listed(camera_pose), "plane": _listed(plane),
                    "generator": generator, "config": config, "time_limit_s": time_limit_s}
        fields.update({k: v for k, v in optional.items() if v is not None})
        return self._request("POST", "/plan", fields)

    def _request(self, method: str, path: str, body: dict | None = None) -> dict:
        data = None if body is None else json.dumps(body).encode()
        request = urllib.request.Request(self.url + path, data=data, method=method,
                                         headers={"Content-Type": "application/json"})
        try:
            with urllib.request.urlopen(request, timeout=self.timeout) as answer:
                return json.loads(answer.read())
        except urllib.error.HTTPError as err:
            text = err.read().decode(errors="replace")
            try:
                message = json.loads(text).get("error", text)
            except (json.JSONDecodeError, AttributeError):
                message = text
            raise ServerError(err.code, message) from None


def _pixel(value):
    """(u, v) as two floats, or "u,v" as it is (the server checks it as the CLI does)."""
    return value if value is None or isinstance(value, str) else [float(v) for v in value]


def _listed(value):
    return None if value is None or isinstance(value, str | dict) else np.asarray(value, np.float64).tolist()


def _intrinsics(value) -> dict:
    if isinstance(value, dict):
        return value
    if isinstance(value, str | Path):
        return json.loads(Path(value).read_text())
    K = np.asarray(value, np.float64)
    if K.shape != (3, 3):
        raise ValueError(f"intrinsics: expected a JSON file, a mapping or a (3, 3) K, got shape {K.shape}")
    return {"K": K.tolist()}


def _encoded(value, what: str) -> str:
    """A file's bytes (a path) or an array encoded (PNG; float depth as .npy), in base64."""
    if isinstance(value, str | Path):
        path = Path(value)
        if not path.is_file():
            raise FileNotFoundError(f"{what}: file not found: {path}")
        data = path.read_bytes()
    else:
        array = np.asarray(value)
        buffer = io.BytesIO()
        if np.issubdtype(array.dtype, np.floating):
            np.save(buffer, array.astype(np.float32))
        else:
            from PIL import Image

            Image.fromarray(array.astype(np.uint8) * 255 if array.dtype == bool else array).save(buffer, "PNG")
        data = buffer.getvalue()
    return base64.b64encode(data).decode()


def plan_remote(args, out: OutputFolder) -> int:
    """``selgrasp plan --server URL``: the CLI's arguments sent to the server, its answer written to ``out``
    (``args.out``: summary.json, grasps.npz, trajectory.csv) and printed as the local plan prints it."""
    if args.gripper or args.backend or args.config:
        raise UsageError("--server: the server's own --gripper, --backend and --config apply; "
                         "give per-request settings through selgrasp.client.Client.plan(config=...)")
    try:
        joints = None if args.joints is None else _json_value(args.joints, "q")
        pose = None if args.camera_pose is None else _json_value(args.camera_pose, "T_base_camera")
        plane = args.plane if args.plane in (None, "auto", "none") else json.loads(Path(args.plane).read_text())
        plan = Client(args.server).plan(args.rgb, args.depth, args.intrinsics, args.depth_scale, mask=args.mask,
                                        target_pixel=args.target_pixel, target=args.target, joints=joints,
                                        camera_pose=pose, plane=plane, seed=args.seed, generator=args.generator,
                                        grasps="all")
    except ServerError as err:
        if err.status == 400:  # the server refused the inputs
            raise UsageError(err.message) from None
        raise RuntimeError(f"--server: {err}") from None
    except (OSError, ValueError) as err:  # no server there, a missing file, bad JSON
        raise RuntimeError(f"--server {args.server}: {err}") from None
    with out.writing() as folder:
        written = write_remote_outputs(folder, plan)
    print(f"{plan['funnel']['candidates']} candidates from {plan['config']['grasp_generator']}: "
          + " -> ".join(f"{k} {v}" for k, v in plan["funnel"].items() if k != "candidates"))
    chosen = plan["chosen"]
    if chosen is None:
        print("no grasp survived every stage (an answer, not an error); summary.json lists the rejections")
    else:
        print(f"chosen grasp {chosen['index']}: score {chosen['score']:.3f}, width {chosen['width'] * 1e3:.1f} mm")
    print(f"planned by {args.server} in {sum(plan['timings_ms'].values()):.0f} ms; wrote {len(written)} files to "
          f"{args.out}", file=sys.stderr)
    return 0


def _json_value(path: str, key: str):
    data = json.loads(Path(path).read_text())
    return data[key] if isinstance(data, dict) and key in data else data


def write_remote_outputs(out_dir, plan: dict) -> list[Path]:
    """``summary.json``, ``grasps.npz`` (every candidate: poses, widths, scores, valid, collision_free and,
    with a robot pose, ik_ok, as the local plan writes them) and ``trajectory.csv`` from a server's plan made
    with ``grasps="all"``."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    g, stages = plan["grasps"], plan["grasps"]["stages"]
    write_grasps(out / "grasps.npz", np.asarray(g["poses"], np.float32).reshape(-1, 4, 4),
                 np.asarray(g["widths"], np.float32), np.asarray(g["scores"], np.float32),
                 np.asarray(stages["generated"], bool),
                 np.asarray(stages["collision_free"], bool),
                 None if "reachable" not in stages else np.asarray(stages["reachable"], bool))
    (out / "summary.json").write_text(json.dumps(plan, indent=1))
    written = [out / "grasps.npz", out / "summary.json"]
    if plan["trajectory"] is not None:
        trajectory = plan["trajectory"]
        written.append(write_trajectory(out / "trajectory.csv", np.asarray(trajectory["t"]),
                                        np.asarray(trajectory["q"])))
    return written
