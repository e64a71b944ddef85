"""Grasps on real RGB-D frames: the nine tabletop captures of ``../shared/real/tabletop`` (RealSense-class,
640x480, no camera pose), one plan per object with default settings, judged by oracles independent of the
pipeline.

    .venv/bin/python benchmarks/bench_real.py [--frames 000000,000004] [--processes 1] [--out DIR]

Per object (masks: ``benchmarks/real_tabletop/masks``, hand-drawn outlines cut to what stands above the table):
- the funnel (candidates -> score -> orientation -> collision-free) and whether a grasp is chosen;
- **collision** (exact oracle): the deepest point of the frame's raw cloud (every valid pixel, not
  downsampled) inside the gripper's meshes at the chosen grasp and width (``trimesh`` signed distance, not
  our grids); a grasp with a point more than ``PENETRATION_LIMIT`` inside fails;
- **table**: the gripper's lowest mesh vertex (at the grasp's width and closed on the target's raw points)
  against the table's plane fitted to the whole frame by ``real_tabletop/make_masks.py`` (the camera cannot
  see under the object); more than ``PENETRATION_LIMIT`` below fails;
- **between the pads**: target points (its mask's raw points) in the box the pads sweep as they close (across
  the pads' faces, over their width and length); at least ``MIN_BETWEEN`` of them pass; ``covered``: the
  target's extent along the approach inside that box, mm (a grasp by the top 8 mm of a box covers 8);
- **--target-pixel**: the mask ``selgrasp plan --target-pixel`` selects from the object's innermost pixel,
  its IoU with the hand-made mask;
- time per plan, warm (after one plan on the first frame; compiles that a new shape needs are counted), and
  ``--processes`` whole ``selgrasp plan`` processes (files in, files out).
Prints a table per object and the totals; writes ``DIR/real.json``, ``DIR/real-*.png`` (the chosen grasps
drawn on each frame's masks; with ``--photos P``, on its colour image too, into P) and ``DIR/real-*-3d.png``
(one grasp per frame in 3D, on the cloud). Skips with a message when ``../shared/real`` is absent.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from PIL import Image
from scipy import ndimage

ROOT = Path(__file__).resolve().parents[1]
MASKS = ROOT / "benchmarks" / "real_tabletop" / "masks"
from real_tabletop import make_masks  # noqa: E402  (benchmarks/ is first on sys.path)

from selgrasp.backend import package_versions  # noqa: E402
from selgrasp.config import PipelineConfig  # noqa: E402
from selgrasp.kernels.backproject import backproject  # noqa: E402
from selgrasp.models.segmentation import select_at_pixel  # noqa: E402
from selgrasp.pipeline import run  # noqa: E402
from selgrasp.robot.grippers import load_gripper  # noqa: E402
from selgrasp.transforms import project_points  # noqa: E402

PENETRATION_LIMIT = 0.003  # m: a scene point deeper inside the gripper, or the gripper deeper below the table
MIN_BETWEEN = 20  # target points between the pads for the object to count as held there
_MM = 1e3 * PENETRATION_LIMIT
ORACLES = (  # (name in the totals, verdict on a chosen grasp's row)
    (f"collision-free (<= {_MM:g} mm inside)", lambda row: row["penetration_mm"] <= _MM),
    (f"above the table (<= {_MM:g} mm below)", lambda row: row["below_table_mm"] <= _MM),
    ("target between the pads", lambda row: row["between"] >= MIN_BETWEEN),
)


def deepest_inside(gripper, pose, width, points) -> float:
    """Metres: the deepest of ``points`` (camera frame) inside the gripper's meshes at ``pose``, ``width``
    (0 when none is inside); exact signed distance to each mesh (trimesh), for points in its bounding box."""
    import trimesh

    local = (points - pose[:3, 3]) @ pose[:3, :3]
    deepest = 0.0
    for part in gripper.collision_parts(width):
        lo, hi = part.bounds
        near = local[np.all((local > lo) & (local < hi), axis=1)]
        if len(near):
            deepest = max(deepest, float(trimesh.proximity.signed_distance(part, near).max()))
    return max(deepest, 0.0)


def below_table(gripper, pose, width, plane, target) -> float:
    """Metres the gripper's lowest mesh vertex lies below ``plane`` (0 if above), open at ``width`` and closed
    until the target's raw points between the pads stop it (fully where none is there)."""
    between = gripper.in_pad_sweep(pose, width, target)
    lowest = np.inf
    for w in (width, float(np.ptp(between[:, 0])) if len(between) else 0.0):
        for part in gripper.collision_parts(w):
            v = part.vertices @ pose[:3, :3].T + pose[:3, 3]
            lowest = min(lowest, float((v @ plane[:3] + plane[3]).min()))
    return max(-lowest, 0.0)


def between_pads(gripper, pose, width, target) -> tuple[int, float]:
    """(target points in the box the pads sweep closing, the target's extent along the approach there, m)."""
    z = gripper.in_pad_sweep(pose, width, target)[:, 2]
    return len(z), float(np.ptp(z)) if len(z) else 0.0


def innermost_pixel(mask: np.ndarray) -> tuple[int, int]:
    v, u = np.unravel_index(np.argmax(ndimage.distance_transform_edt(mask)), mask.shape)
    return int(u), int(v)


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


def plan_object(observation, mask, config, gripper, cloud, table) -> dict:
    start = time.perf_counter()
    result = run(observation._replace(mask=mask), config)
    row = {"seconds": time.perf_counter() - start, "funnel": {k: int(m.sum()) for k, m in result.stage_masks.items()},
           "generator": result.config.grasp_generator, "chosen": result.chosen is not None,
           "support": result.support.to_dict(), "rejections": result.rejections}
    if result.chosen is not None:
        pose = result.grasps.poses[result.chosen].astype(np.float64)
        width = float(result.grasps.widths[result.chosen])
        target = cloud_of(observation, mask)
        count, covered = between_pads(gripper, pose, width, target)
        row.update(pose=pose.tolist(), width=width, penetration_mm=1e3 * deepest_inside(gripper, pose, width, cloud),
                   below_table_mm=1e3 * below_table(gripper, pose, width, table, target), between=count,
                   covered_mm=1e3 * covered)
    return row


def cloud_of(observation, mask=None) -> np.ndarray:
    """``(N, 3)`` camera-frame points (m) of the valid pixels of ``mask`` (default: the whole frame, raw)."""
    points, valid = backproject(observation.depth, observation.K, mask, 0.15, 3.0)
    return np.asarray(points, np.float64)[np.asarray(valid)]


def process_seconds(name: str, mask: np.ndarray) -> float:
    """Wall time of one ``selgrasp plan`` process on the frame ``name`` with ``mask`` (files in and out)."""
    frames = make_masks.FRAMES
    with tempfile.TemporaryDirectory() as tmp:
        Image.fromarray(mask.astype(np.uint8) * 255).save(f"{tmp}/mask.png")
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "selgrasp.cli", "plan", "--rgb", str(frames / f"{name}-color.png"),
                        "--depth", str(frames / f"{name}-depth.png"), "--depth-scale", "1000", "--intrinsics",
                        str(frames / "intrinsics.json"), "--mask", f"{tmp}/mask.png", "--out", f"{tmp}/out"],
                       check=True, capture_output=True)
        return time.perf_counter() - start


def glyph(gripper, pose, width) -> np.ndarray:
    """``(4, 2, 3)`` segments of a grasp's symbol, camera frame: the pads' inner faces from the fingertips to
    their backs, the bar between the backs and a 5 cm stem back along the approach."""
    offset = gripper.finger_offset(np.array([width]))[0]
    pad = gripper.finger_parts[0].bounds
    back, tip, half = offset[2] + pad[0, 2], offset[2] + pad[1, 2], offset[0]
    local = np.array([[[-half, 0, tip], [-half, 0, back]], [[half, 0, tip], [half, 0, back]],
                      [[-half, 0, back], [half, 0, back]], [[0, 0, back], [0, 0, back - 0.05]]])
    return local @ pose[:3, :3].T + pose[:3, 3]


def draw(observation, labels, rows, gripper, path: Path, photo: bool) -> None:
    """Each chosen grasp's symbol (green: passes every oracle, red: fails one) and the object's name at its
    mask (grey: no grasp), on the colour image (``photo``) or on the masks alone (the frames' licence keeps
    their pictures out of the repository: what is committed is drawn on the masks)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    fig, ax = plt.subplots(figsize=(6.4, 4.8))
    if photo:
        ax.imshow(observation.rgb)
    else:
        colours = np.vstack([[1.0, 1.0, 1.0], plt.get_cmap("tab20")(np.arange(labels.max()) % 20)[:, :3]])
        ax.imshow(np.where((observation.depth > 0)[..., None] & (labels == 0)[..., None], 0.85, colours[labels]))
    for row in rows:
        u, v = row["label_pixel"]
        ax.text(u, v, row["object"], fontsize=4, color="white" if row["chosen"] else "silver",
                bbox={"facecolor": "black", "alpha": 0.4, "pad": 0.5, "linewidth": 0})
        if not row["chosen"]:
            continue
        uv = project_points(observation.K, glyph(gripper, np.asarray(row["pose"]), row["width"]))
        ax.add_collection(LineCollection(uv, colors="lime" if row["ok"] else "red", linewidths=1.2))
    ax.set_xlim(0, observation.depth.shape[1])
    ax.set_ylim(observation.depth.shape[0], 0)
    ax.set_axis_off()
    fig.savefig(path, dpi=150, bbox_inches="tight")
    plt.close(fig)


def draw_3d(observation, row, gripper, cloud, path: Path) -> None:
    """One object's chosen grasp in 3D: the raw cloud within 15 cm of the grasp centre (target in orange) and
    the gripper's mesh edges at the grasp's width."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    from selgrasp.report import gripper_outline

    pose = np.asarray(row["pose"])
    centre = pose[:3, 3] + gripper.tcp_depth * pose[:3, 2]
    near = cloud[np.linalg.norm(cloud - centre, axis=1) < 0.15]
    target = cloud_of(observation, row["mask"])
    fig = plt.figure(figsize=(4, 4))
    ax = fig.add_subplot(projection="3d")
    ax.scatter(*near[::3].T, s=0.3, c="grey", alpha=0.5)
    ax.scatter(*target[::2].T, s=0.5, c="tab:orange")
    edges = gripper_outline(gripper, row["width"]) @ pose[:3, :3].T + pose[:3, 3]
    ax.add_collection3d(Line3DCollection(edges, colors="tab:blue", linewidths=0.6))
    for axis in "xyz":
        getattr(ax, f"set_{axis}lim")(centre["xyz".index(axis)] - 0.15, centre["xyz".index(axis)] + 0.15)
    ax.view_init(elev=-60, azim=-90)  # roughly the camera's view (camera frame: y down, z forward)
    ax.set_title(f"{row['frame']} {row['object']}", fontsize=8)
    ax.set_axis_off()
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", help="comma-separated frame names (default: all nine)")
    parser.add_argument("--processes", type=int, default=1, help="whole `selgrasp plan` processes timed")
    parser.add_argument("--config", help="YAML PipelineConfig (default: the defaults)")
    parser.add_argument("--photos", type=Path, help="also draw the grasps on the colour images, into this folder "
                        "(keep it out of the repository: the frames' licence)")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results" / "real")
    args = parser.parse_args()
    if not make_masks.FRAMES.is_dir():
        print(f"bench_real: skipped: the real frames are not here: {make_masks.FRAMES}")
        return 0
    specs = json.loads((MASKS.parent / "objects.json").read_text())["frames"]
    names = args.frames.split(",") if args.frames else list(specs)
    config = PipelineConfig.from_yaml(args.config) if args.config else PipelineConfig()
    gripper = load_gripper(config.gripper)
    args.out.mkdir(parents=True, exist_ok=True)
    rows, warm = [], False
    for name in names:
        observation = make_masks.load_frame(name)
        labels = np.asarray(Image.open(MASKS / f"{name}.png"))
        cloud, table = cloud_of(observation), make_masks.table_plane(observation, specs[name].get("table_pixel"))
        frame_rows = []
        for k, obj in enumerate(specs[name]["objects"], start=1):
            mask = labels == k
            if not warm:  # one plan to compile before the timed ones
                run(observation._replace(mask=mask), config)
                warm = True
            row = {"frame": name, "object": obj["name"], **plan_object(observation, mask, config, gripper, cloud,
                                                                      table)}
            row["label_pixel"] = innermost_pixel(mask)
            row["ok"] = bool(row["chosen"] and all(passes(row) for _, passes in ORACLES))
            try:
                selected = select_at_pixel(observation, row["label_pixel"])
                row["pixel_iou"] = iou(selected.mask, mask)
            except ValueError as err:
                row["pixel_iou"], row["pixel_error"] = 0.0, str(err)
            frame_rows.append(row)
            print(_line(row), flush=True)
        draw(observation, labels, frame_rows, gripper, args.out / f"real-{name}.png", photo=False)
        if args.photos:
            args.photos.mkdir(parents=True, exist_ok=True)
            draw(observation, labels, frame_rows, gripper, args.photos / f"real-{name}.png", photo=True)
        shown = next((r for r in frame_rows if r["chosen"]), None)
        if shown is not None:
            draw_3d(observation, {**shown, "mask": labels == 1 + frame_rows.index(shown)}, gripper, cloud,
                    args.out / f"real-{name}-3d.png")
        rows.extend(frame_rows)
    seconds = [process_seconds(r["frame"], np.asarray(Image.open(MASKS / f"{r['frame']}.png")) == 1)
               for r in rows[: args.processes]]
    totals = _totals(rows, seconds)
    (args.out / "real.json").write_text(json.dumps({"date": time.strftime("%Y-%m-%d %H:%M"), "versions":
                                                    package_versions(), "totals": totals, "objects": rows}, indent=1))
    (args.out / "real.md").write_text(_markdown(rows, totals))
    print("\n" + "\n".join(f"{k}: {v}" for k, v in totals.items()))
    return 0


def _markdown(rows: list[dict], totals: dict) -> str:
    lines = ["| frame | object | funnel (generated > score > orientation > free) | grasp | inside (mm) | "
             "below table (mm) | points between pads | covered (mm) | pixel IoU | s |",
             "|---|---|---|---|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        grasp = ("good" if r["ok"] else "fails an oracle") if r["chosen"] else "none"
        cells = ([f"{r['penetration_mm']:.1f}", f"{r['below_table_mm']:.1f}", str(r["between"]),
                  f"{r['covered_mm']:.0f}"] if r["chosen"] else ["", "", "", ""])
        lines.append(f"| {r['frame']} | {r['object']} | {' > '.join(map(str, r['funnel'].values()))} | {grasp} | "
                     + " | ".join(cells) + f" | {r['pixel_iou']:.2f} | {r['seconds']:.2f} |")
    return "\n".join(lines + [""] + [f"- {k}: {v}" for k, v in totals.items()]) + "\n"


def _line(row: dict) -> str:
    funnel = " > ".join(str(v) for v in row["funnel"].values())
    grasp = (f"pen {row['penetration_mm']:4.1f} mm  below {row['below_table_mm']:4.1f} mm  between "
             f"{row['between']:4d}  covered {row['covered_mm']:4.0f} mm" if row["chosen"] else "no grasp")
    return (f"{row['frame']} {row['object']:<16} {funnel:<26} {grasp:<62} {'OK ' if row['ok'] else 'bad'} "
            f"iou {row['pixel_iou']:.2f}  {row['seconds']:.2f} s")


def _totals(rows: list[dict], process_s: list[float]) -> dict:
    n = len(rows)
    chosen = [r for r in rows if r["chosen"]]
    return {"objects": n, "chosen": f"{len(chosen)} / {n}",
            **{name: f"{sum(passes(r) for r in chosen)} / {len(chosen)}" for name, passes in ORACLES},
            "all three (good grasps)": f"{sum(r['ok'] for r in rows)} / {n}",
            "--target-pixel IoU >= 0.8": f"{sum(r['pixel_iou'] >= 0.8 for r in rows)} / {n}",
            "warm plan median / max (s)": f"{np.median([r['seconds'] for r in rows]):.2f} / "
                                          f"{max(r['seconds'] for r in rows):.2f}",
            "process (s)": ", ".join(f"{s:.1f}" for s in process_s)}


if __name__ == "__main__":
    raise SystemExit(main())
