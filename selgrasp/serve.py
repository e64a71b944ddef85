"""``selgrasp serve``: a long-running planner over HTTP (FastAPI on uvicorn), compiled once at start.

    GET  /health   {"status": "ok", "planning": bool, "waiting": int, "served": int, "warmup_s", ...}
    GET  /config   the planner's PipelineConfig (``to_dict``), gripper and image size
    POST /plan     one capture -> the plan (``plan_response``), as JSON

A plan request is JSON (images base64) or multipart (images as files, the rest as form fields), with
``selgrasp plan``'s arguments by name: ``rgb`` (PNG/JPG), ``depth`` (uint16 PNG or ``.npy`` float metres),
``depth_scale``, ``intrinsics`` ({"K": 3x3}, {"fx","fy","cx","cy"} or Open3D's), one of ``mask`` (PNG),
``target_pixel`` ([u, v] or "u,v") or ``target`` (a class of the bundled segmenter); optional ``joints`` (6,)
rad or ``camera_pose`` (4, 4) ``T_base_camera``, ``plane`` ("auto", "none", [a, b, c, d] or {"plane",
"frame"}), ``seed``, ``generator``, ``config`` (PipelineConfig fields over the server's, nested mappings),
``grasps`` ("survivors", the default: the verified grasps best first, or "all": every candidate with its
stage flags) and ``time_limit_s`` (a tighter limit than the server's). Multipart form fields that hold lists
or mappings are JSON text.

One plan runs at a time (on the compute device); up to ``queue`` more wait, and a request beyond them gets a
429. A bad request gets a 400 whose ``error`` is the message the CLI prints; a plan that runs past
``time_limit_s`` (counted from its arrival) is cut at its next stage and answered with a 504; either way the
server goes on serving. Errors are ``{"error": "..."}``.
"""

import base64
import binascii
import json
import logging
import math
import tempfile
import threading
import time
from argparse import Namespace
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from .config import PipelineConfig
from .plan_inputs import plan_inputs
from .planner import Planner
from .report import summary

log = logging.getLogger("selgrasp")
FIELDS = ("rgb", "depth", "depth_scale", "intrinsics", "mask", "target_pixel", "target", "joints", "camera_pose",
          "plane", "seed", "generator", "config", "grasps", "time_limit_s")
FILES = ("rgb", "depth", "mask")  # images: base64 in JSON, files in multipart
STRUCTURED = ("intrinsics", "joints", "camera_pose", "plane", "config")  # JSON text in multipart form fields


class BadRequest(ValueError):
    """A request the planner cannot take; its message names the field."""


class PlanCut(RuntimeError):
    """A plan stopped at a stage boundary because it ran past the time limit."""


class PlanService:
    """Plans requests with one ``Planner``: one at a time on a worker thread, at most ``queue`` waiting.
    ``time_limit_s``: a request still planning this long after it arrived is cut at its next stage."""

    def __init__(self, planner: Planner, queue: int = 4, time_limit_s: float = 30.0):
        if queue < 0 or not time_limit_s > 0:
            raise ValueError(f"queue: expected >= 0 and time_limit_s > 0, got {queue} and {time_limit_s}")
        self.planner, self.queue, self.time_limit_s = planner, queue, time_limit_s
        self.worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="selgrasp-plan")
        self._lock = threading.Lock()
        self.admitted = 0  # planning or waiting
        self.served = 0

    def admit(self) -> bool:
        """Take a request in (True), or refuse it when one is planning and ``queue`` are waiting."""
        with self._lock:
            if self.admitted > self.queue:
                return False
            self.admitted += 1
            return True

    def release(self) -> None:
        with self._lock:
            self.admitted -= 1
            self.served += 1

    def health(self) -> dict:
        return {"status": "ok", "planning": self.admitted > 0, "waiting": max(self.admitted - 1, 0),
                "queue": self.queue, "served": self.served, "gripper": self.planner.config.gripper,
                "image_size": list(self.planner.image_size), "warmup_s": self.planner.warmup_s,
                "time_limit_s": self.time_limit_s}

    def plan(self, fields: dict, arrived: float) -> dict:
        """The response to one request's ``fields`` (see the module docstring); runs on the worker."""
        unknown = sorted(set(fields) - set(FIELDS))
        if unknown:
            raise BadRequest(f"unknown field(s) {unknown}; expected some of {list(FIELDS)}")
        which = fields.get("grasps", "survivors")
        if which not in ("survivors", "all"):
            raise BadRequest(f"grasps: expected 'survivors' or 'all', got {which!r}")
        try:
            limit = min(self.time_limit_s, float(fields.get("time_limit_s", self.time_limit_s)))
        except (TypeError, ValueError):
            raise BadRequest(f"time_limit_s: expected a number of seconds, got {fields['time_limit_s']!r}") from None
        deadline = arrived + limit

        def progress(stage: str) -> None:
            if time.monotonic() > deadline:
                raise PlanCut(f"the plan ran past the time limit of {limit:g} s and was cut before stage {stage}")

        with tempfile.TemporaryDirectory(prefix="selgrasp-serve-") as tmp:
            args = _arguments(fields, Path(tmp))
            config = self._config(fields.get("config"))
            try:
                config, observation, state = plan_inputs(args, config)
            except (ValueError, FileNotFoundError) as err:
                raise BadRequest(str(err)) from None
            try:
                result = self.planner.plan(observation, state, config=config, progress=progress)
            except ValueError as err:  # the pipeline's own input checks
                raise BadRequest(str(err)) from None
        return plan_response(result, all_grasps=which == "all")

    def _config(self, overrides) -> PipelineConfig:
        base = self.planner.config
        if overrides is None:
            return base
        if not isinstance(overrides, dict):
            raise BadRequest(f"config: expected a mapping of PipelineConfig fields, got {type(overrides).__name__}")
        try:
            config = PipelineConfig.from_dict(overrides, base)
        except (ValueError, TypeError) as err:
            raise BadRequest(str(err)) from None
        if config.gripper != base.gripper:
            raise BadRequest(f"config.gripper: this server plans for {base.gripper!r}; start one for "
                             f"{config.gripper!r} (selgrasp serve --gripper)")
        return config


def plan_response(result, all_grasps: bool = False) -> dict:
    """A ``PlanResult`` as JSON-ready data: ``report.summary``'s (counts, timings, chosen, support,
    rejections, config, versions) and ``funnel`` (grasps left after each stage), ``grasps`` (camera frame:
    ``poses`` (S, 4, 4) m, ``widths`` (S,) m, ``scores``, ``indices`` into the candidates; the survivors best
    first, or with ``all_grasps`` every candidate and its ``stages`` flags) and ``trajectory`` (``t`` (T,) s,
    ``q`` (T, 6) rad, ``marks``; None without a robot pose or a plan)."""
    g = result.grasps
    rows = np.arange(len(g.valid)) if all_grasps else np.asarray(result.ranking, int)
    grasps = {"indices": rows.tolist(), "poses": np.asarray(g.poses)[rows].tolist(),
              "widths": np.asarray(g.widths)[rows].tolist(), "scores": np.asarray(g.scores)[rows].tolist()}
    if all_grasps:
        grasps["stages"] = {name: np.asarray(mask)[rows].tolist() for name, mask in result.stage_masks.items()}
    trajectory = None
    if result.trajectory is not None:
        trajectory = {"t": result.trajectory.t.tolist(), "q": result.trajectory.q.tolist(),
                      "marks": result.trajectory_marks}
    funnel = {"candidates": int(result.counts["candidates"]),
              **{name: int(np.sum(mask)) for name, mask in result.stage_masks.items()}}
    return _plain({**summary(result), "funnel": funnel, "grasps": grasps, "trajectory": trajectory})


def _plain(value):
    """``value`` with NumPy scalars and arrays as Python numbers and lists, and NaN and infinities as None
    (JSON has none: an invalid candidate's score, a failed IK's cost)."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return _plain(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _arguments(fields: dict, tmp: Path) -> Namespace:
    """``plan_inputs``' arguments from a request's fields: images and JSON values written to files in ``tmp``."""
    for name in ("rgb", "depth", "depth_scale", "intrinsics"):
        if fields.get(name) is None:
            raise BadRequest(f"{name}: required")
    targets = [name for name in ("mask", "target_pixel", "target") if fields.get(name) is not None]
    if len(targets) != 1:
        raise BadRequest(f"give one of mask, target_pixel or target; got {targets or 'none'}")
    if fields.get("joints") is not None and fields.get("camera_pose") is not None:
        raise BadRequest("give joints or camera_pose, not both")
    args = Namespace(rgb=None, depth=None, mask=None, intrinsics=None, joints=None, camera_pose=None, plane=None,
                     target_pixel=None, target=None, segmenter_weights=None, seed=None, generator=None,
                     gripper=None, backend=None, config=None)
    for name in FILES:
        if fields.get(name) is not None:
            data = fields[name]
            suffix = ".npy" if name == "depth" and data[:6] == b"\x93NUMPY" else ".png"
            setattr(args, name, _write(tmp / f"{name}{suffix}", data))
    for name in ("intrinsics", "joints", "camera_pose"):
        if fields.get(name) is not None:
            setattr(args, name, _write(tmp / f"{name}.json", json.dumps(fields[name]).encode()))
    plane = fields.get("plane")
    if plane is not None:
        args.plane = plane if plane in ("auto", "none") else _write(tmp / "plane.json", json.dumps(plane).encode())
    pixel = fields.get("target_pixel")
    if pixel is not None:
        args.target_pixel = pixel if isinstance(pixel, str) else ",".join(str(v) for v in np.ravel(pixel))
    args.target, args.generator = fields.get("target"), fields.get("generator")
    try:
        args.depth_scale = float(fields["depth_scale"])
        args.seed = None if fields.get("seed") is None else int(fields["seed"])
    except (TypeError, ValueError):
        raise BadRequest(f"depth_scale and seed: expected numbers, got {fields['depth_scale']!r} and "
                         f"{fields.get('seed')!r}") from None
    return args


def _write(path: Path, data: bytes) -> str:
    path.write_bytes(data)
    return str(path)


def decode_json_request(body: dict) -> dict:
    """A JSON request's fields with its images decoded from base64."""
    if not isinstance(body, dict):
        raise BadRequest(f"expected a JSON object of fields, got {type(body).__name__}")
    fields = dict(body)
    for name in FILES:
        if isinstance(fields.get(name), str):
            try:
                fields[name] = base64.b64decode(fields[name], validate=True)
            except (binascii.Error, ValueError):
                raise BadRequest(f"{name}: expected the file's bytes in base64") from None
        elif fields.get(name) is not None:
            raise BadRequest(f"{name}: expected the file's bytes in base64, got {type(fields[name]).__name__}")
    return fields


async def decode_multipart_request(form) -> dict:
    """A multipart request's fields: files as bytes, JSON text parsed where a list or mapping is expected."""
    fields = {}
    for name, value in form.multi_items():
        if hasattr(value, "read"):  # an uploaded file
            fields[name] = await value.read()
        elif name in STRUCTURED and value not in ("auto", "none"):
            try:
                fields[name] = json.loads(value)
            except json.JSONDecodeError as err:
                raise BadRequest(f"{name}: expected JSON text, got {value[:80]!r} ({err})") from None
        else:
            fields[name] = value
    return fields


def create_app(service: PlanService):
    """The FastAPI application serving ``service`` (this module has no ``from __future__ import annotations``:
    FastAPI reads the endpoints' annotations, ``Request`` among them, at run time)."""
    import asyncio

    from fastapi import FastAPI, Request
    from fastapi.responses import JSONResponse

    app = FastAPI(title="selgrasp", summary="selective 6-DoF grasp planning")

    def error(status: int, message: str) -> JSONResponse:
        return JSONResponse({"error": message}, status_code=status)

    @app.get("/health")
    def health() -> dict:
        return service.health()

    @app.get("/config")
    def config() -> dict:
        return {"config": _plain(service.planner.config.to_dict()), "gripper": service.planner.config.gripper,
                "image_size": list(service.planner.image_size)}

    @app.post("/plan")
    async def plan(request: Request):
        arrived = time.monotonic()
        try:
            if request.headers.get("content-type", "").startswith("multipart/form-data"):
                fields = await decode_multipart_request(await request.form())
            else:
                try:
                    body = json.loads(await request.body())
                except (json.JSONDecodeError, UnicodeDecodeError) as err:
                    return error(400, f"expected a JSON object or multipart/form-data ({err})")
                fields = decode_json_request(body)
        except BadRequest as err:
            return error(400, str(err))
        except Exception as err:  # noqa: BLE001  a body the framework could not read: still a JSON answer
            log.exception("reading a request failed")
            return error(500, f"could not read the request: {type(err).__name__}: {err}")
        if not service.admit():
            return error(429, f"busy: one plan running and {service.queue} waiting; try again shortly")
        try:
            response = await asyncio.get_running_loop().run_in_executor(service.worker, service.plan, fields, arrived)
            return JSONResponse(response)
        except BadRequest as err:
            return error(400, str(err))
        except PlanCut as err:
            return error(504, str(err))
        except Exception as err:  # noqa: BLE001  the server outlives any one request
            log.exception("plan failed")
            return error(500, f"{type(err).__name__}: {err}")
        finally:
            service.release()

    return app


def serve(planner: Planner, host: str = "127.0.0.1", port: int = 8765, queue: int = 4,
          time_limit_s: float = 30.0) -> None:
    """Serve ``planner`` (already warm) until interrupted (Ctrl-C or SIGTERM)."""
    import uvicorn

    app = create_app(PlanService(planner, queue, time_limit_s))
    uvicorn.run(app, host=host, port=port, log_level="warning")


