"""``selgrasp serve`` as a robot program meets it: a real server process on localhost, real HTTP requests (the
stdlib client and raw JSON/multipart posts), good and bad ones, concurrent clients, a shutdown."""

from __future__ import annotations

import base64
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

pytest.importorskip("fastapi", reason="selgrasp serve needs the serve extra (fastapi, uvicorn)")
pytest.importorskip("uvicorn", reason="selgrasp serve needs the serve extra (fastapi, uvicorn)")

from selgrasp.client import Client, ServerError  # noqa: E402

EXAMPLE = Path(__file__).resolve().parents[1] / "selgrasp" / "assets" / "example"
JOINTS = json.loads((EXAMPLE / "joints.json").read_text())["q"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def server():
    """A server with room for one waiting request (``--queue 1``), warm before the first request."""
    port = _free_port()
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    process = subprocess.Popen([sys.executable, "-m", "selgrasp.cli", "serve", "--port", str(port), "--queue", "1"],
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    client = Client(f"http://127.0.0.1:{port}", timeout=300)
    deadline = time.monotonic() + 600
    while True:
        try:
            client.health()
            break
        except OSError:
            if process.poll() is not None or time.monotonic() > deadline:
                process.kill()
                pytest.fail(f"the server did not start:\n{process.stdout.read()}")
            time.sleep(0.5)
    yield process, client
    if process.poll() is None:
        process.kill()


def _plan(client: Client, **kwargs) -> dict:
    args = dict(mask=EXAMPLE / "mask.png", joints=JOINTS) | kwargs
    return client.plan(EXAMPLE / "rgb.png", EXAMPLE / "depth.png", EXAMPLE / "intrinsics.json", 1000.0, **args)


def _post(url: str, data: bytes, content_type: str) -> tuple[int, dict]:
    request = urllib.request.Request(url, data=data, method="POST", headers={"Content-Type": content_type})
    try:
        with urllib.request.urlopen(request, timeout=300) as answer:
            return answer.status, json.loads(answer.read())
    except urllib.error.HTTPError as err:
        return err.code, json.loads(err.read())


def _multipart(fields: dict, files: dict) -> tuple[bytes, str]:
    boundary = "selgrasp-test-boundary"
    parts = []
    for name, value in fields.items():
        parts.append(f'--{boundary}\r\nContent-Disposition: form-data; name="{name}"\r\n\r\n{value}\r\n'.encode())
    for name, path in files.items():
        head = f'--{boundary}\r\nContent-Disposition: form-data; name="{name}"; filename="{Path(path).name}"\r\n'
        parts.append(head.encode() + b"Content-Type: image/png\r\n\r\n" + Path(path).read_bytes() + b"\r\n")
    return b"".join(parts) + f"--{boundary}--\r\n".encode(), f"multipart/form-data; boundary={boundary}"


def test_the_server_plans_refuses_bad_requests_queues_and_stops(server, tmp_path):
    process, client = server
    health = client.health()
    assert health["status"] == "ok" and health["warmup_s"] > 0 and health["image_size"] == [640, 480]
    assert client.config()["gripper"] == "robotiq_2f140"
    chosen = _plans_alike_from_json_multipart_and_arrays(client)
    _refuses_bad_requests(client, tmp_path)
    _queues_one_and_refuses_the_rest(client)
    _the_plan_command_plans_on_it(client, tmp_path, chosen)
    assert client.health()["served"] >= 15  # it kept serving through every bad request
    process.send_signal(signal.SIGINT)
    assert process.wait(timeout=30) == 0


def _example_arrays() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The example scene's rgb, depth (m) and mask as arrays."""
    mask = np.asarray(Image.open(EXAMPLE / "mask.png")) > 0
    depth = np.asarray(Image.open(EXAMPLE / "depth.png")).astype(np.float32) / 1000
    return np.asarray(Image.open(EXAMPLE / "rgb.png").convert("RGB")), depth, mask


def _plans_alike_from_json_multipart_and_arrays(client) -> int:
    """The example planned as JSON (the client), multipart and arrays: the same grasp; its index."""
    plan = _plan(client)  # JSON, images base64 (the client)
    assert plan["chosen"] is not None and plan["trajectory"] is not None
    chosen = plan["chosen"]["index"]
    assert plan["grasps"]["indices"][0] == chosen and plan["funnel"]["reachable"] == len(plan["grasps"]["indices"])
    T = np.asarray(plan["chosen"]["T_base_grasp"])
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-4)
    q = np.asarray(plan["trajectory"]["q"])
    assert q.shape[1] == 6 and np.allclose(q[0], JOINTS, atol=1e-6)

    body, kind = _multipart({"depth_scale": "1000", "intrinsics": (EXAMPLE / "intrinsics.json").read_text(),
                             "joints": json.dumps(JOINTS)},
                            {"rgb": EXAMPLE / "rgb.png", "depth": EXAMPLE / "depth.png", "mask": EXAMPLE / "mask.png"})
    status, multipart = _post(client.url + "/plan", body, kind)
    assert status == 200 and multipart["chosen"]["index"] == chosen  # the same plan, the same seed

    rgb, depth, mask = _example_arrays()  # arrays instead of files
    arrays = client.plan(rgb, depth, json.loads((EXAMPLE / "intrinsics.json").read_text()), 1.0, mask=mask,
                         joints=JOINTS)
    assert arrays["chosen"]["index"] == chosen
    return chosen


def _refuses_bad_requests(client, tmp_path) -> None:
    """A plan past its time limit is a 504; bad fields, files and bodies are 400s naming what is wrong."""
    with pytest.raises(ServerError) as cut:
        _plan(client, time_limit_s=1e-6)
    assert cut.value.status == 504 and "time limit" in cut.value.message

    truncated = tmp_path / "truncated.png"
    truncated.write_bytes((EXAMPLE / "rgb.png").read_bytes()[:100])
    bad = [  # (request, a phrase its 400 names)
        (dict(mask=None, target_pixel=(9000, 10)), "inside the 640x480 image"),
        (dict(joints=[0.0, 1.0]), "--joints"),
        (dict(target_pixel=(300, 200)), "one of mask, target_pixel or target"),
        (dict(config={"filters": {"min_scroe": 0.5}}), "min_scroe"),
        (dict(config={"gripper": "franka_panda"}), "config.gripper"),
        (dict(grasps="some"), "grasps"),
        (dict(plane=[0.0, 0.0, 0.0, 1.0]), "--plane"),
    ]
    for request, phrase in bad:
        with pytest.raises(ServerError) as err:
            _plan(client, **request)
        assert err.value.status == 400 and phrase in err.value.message, (request, err.value)
    for data, phrase in [(b"not json", "expected a JSON object"), (b'{"rgb": "@@@"}', "base64"),
                         (json.dumps({"colour": "x"}).encode(), "unknown field")]:
        status, answer = _post(client.url + "/plan", data, "application/json")
        assert status == 400 and phrase in answer["error"], answer
    small = {"rgb": base64.b64encode(b"\x89PNG").decode(), "depth": base64.b64encode(b"\x89PNG").decode()}
    status, answer = _post(client.url + "/plan", json.dumps(small).encode(), "application/json")
    assert status == 400 and "depth_scale: required" in answer["error"]


def _queues_one_and_refuses_the_rest(client) -> None:
    # concurrent clients: a plan that compiles a new image size keeps the device busy; of three more sent
    # meanwhile one waits (--queue 1) and two are refused with a 429; the waiting one then gets its plan
    rgb, depth, mask = _example_arrays()
    half = {"rgb": rgb[::2, ::2], "depth": depth[::2, ::2], "mask": mask[::2, ::2]}
    K = np.asarray(json.loads((EXAMPLE / "intrinsics.json").read_text())["K"]) * [[0.5], [0.5], [1]]
    answers, threads = [], []

    def send(**kwargs):
        try:
            answers.append(client.plan(**kwargs))
        except ServerError as err:
            answers.append(err)

    slow = threading.Thread(target=send, kwargs=dict(intrinsics=K, depth_scale=1.0, **half))
    slow.start()
    while not client.health()["planning"]:
        time.sleep(0.05)
    for _ in range(3):
        threads.append(threading.Thread(target=send, kwargs=dict(rgb=EXAMPLE / "rgb.png", depth=EXAMPLE / "depth.png",
                                                                 intrinsics=EXAMPLE / "intrinsics.json",
                                                                 depth_scale=1000.0, mask=EXAMPLE / "mask.png")))
        threads[-1].start()
    for thread in [slow, *threads]:
        thread.join()
    refused = [a for a in answers if isinstance(a, ServerError)]
    assert len(answers) == 4 and len(refused) == 2 and all(a.status == 429 for a in refused), answers
    assert all(a["chosen"] is not None for a in answers if isinstance(a, dict))


def _the_plan_command_plans_on_it(client, tmp_path, chosen: int) -> None:
    # selgrasp plan --server writes grasps.npz, summary.json and trajectory.csv as a local plan would
    out = tmp_path / "plan"
    run = subprocess.run([sys.executable, "-m", "selgrasp.cli", "plan", "--server", client.url, "--rgb",
                          str(EXAMPLE / "rgb.png"), "--depth", str(EXAMPLE / "depth.png"), "--depth-scale", "1000",
                          "--intrinsics", str(EXAMPLE / "intrinsics.json"), "--mask", str(EXAMPLE / "mask.png"),
                          "--joints", str(EXAMPLE / "joints.json"), "--out", str(out)],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert f"chosen grasp {chosen}:" in run.stdout
    with np.load(out / "grasps.npz") as grasps:
        assert grasps["poses"].shape == (len(grasps["valid"]), 4, 4) and grasps["ik_ok"][chosen]
    assert json.loads((out / "summary.json").read_text())["chosen"]["index"] == chosen
    assert np.loadtxt(out / "trajectory.csv", delimiter=",", skiprows=1).shape[1] == 7
    command = [a for a in run.args if a not in ("--server", client.url)]  # the server named by the environment
    by_env = subprocess.run(command, capture_output=True, text=True, timeout=300,
                            env=dict(os.environ, SELGRASP_SERVER=client.url))
    assert by_env.returncode == 0 and f"planned by {client.url}" in by_env.stderr, by_env.stderr
