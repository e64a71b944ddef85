"""What ``selgrasp plan`` writes: grasps.npz, clouds, summary.json, trajectory.csv, PNG renders, report.html.

The HTML page is self-contained and works offline: the PNGs are embedded, and a small canvas viewer (plain
JavaScript, no library) shows the scene cloud, the object and the surviving grasps as gripper outlines.
"""

from __future__ import annotations

import base64
import html
import io
import json
from pathlib import Path

import numpy as np

from .backend import package_versions
from .files import write_grasps, write_trajectory
from .pipeline.runner import PlanResult
from .robot.gripper import GripperModel
from .transforms import project_points
from .types import Observation

DRAWN_GRASPS = {"png": 5, "html": 20}  # best survivors drawn
VIEWER_POINTS = 20000  # scene points sent to the HTML viewer at most


def gripper_outline(gripper: GripperModel, width: float) -> np.ndarray:
    """``(E, 2, 3)`` sharp edges of the collision parts at ``width``, grasp frame, metres."""
    segments = []
    for part in gripper.collision_parts(width):
        sharp = part.face_adjacency_edges[part.face_adjacency_angles > 0.3]
        segments.append(part.vertices[sharp])
    return np.concatenate(segments)


def _outlines_in_camera(result: PlanResult, gripper: GripperModel, indices) -> list[np.ndarray]:
    out = []
    for i in indices:
        edges = gripper_outline(gripper, float(result.grasps.widths[i]))
        T = result.grasps.poses[i]
        out.append(edges @ T[:3, :3].T + T[:3, 3])
    return out


def summary(result: PlanResult) -> dict:
    chosen = None
    if result.chosen is not None:
        i = result.chosen
        chosen = {"index": i, "T_camera_grasp": result.grasps.poses[i].tolist(),
                  "width": float(result.grasps.widths[i]), "score": float(result.grasps.scores[i]),
                  "approach_angle_deg": float(np.degrees(result.approach_angle[i])),
                  "rotation_angle_deg": float(np.degrees(result.rotation_angle[i]))}
        if result.joints_grasp is not None:
            chosen["joints_pregrasp_grasp_lift"] = result.joints_grasp[i].tolist()
            chosen["T_base_grasp"] = (result.T_base_camera @ result.grasps.poses[i]).tolist()
    return {"counts": result.counts, "timings_ms": {k: round(v, 3) for k, v in result.timings_ms.items()},
            "chosen": chosen, "survivors": len(result.ranking), "versions": package_versions(),
            "config": result.config.to_dict(),
            "trajectory_s": None if result.trajectory is None else float(result.trajectory.t[-1]),
            "path_rejections": result.path_rejections,
            "support": None if result.support is None else result.support.to_dict(),
            "rejections": result.rejections}


def write_outputs(out_dir, result: PlanResult, observation: Observation, gripper: GripperModel,
                  report: bool = True) -> list[Path]:
    """Write every file ``selgrasp plan`` promises into ``out_dir`` (``report``: also the PNGs and
    report.html, about 2 s on a 2-core CPU); returns their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    g = result.grasps
    write_grasps(out / "grasps.npz", g.poses, g.widths, g.scores, g.valid, result.stage_masks["collision_free"],
                 result.stage_masks.get("reachable"))
    np.save(out / "object_points.npy", result.object_points)
    np.save(out / "scene_points.npy", result.scene_points)
    written = [out / "grasps.npz", out / "object_points.npy", out / "scene_points.npy"]
    if result.trajectory is not None:
        written.append(write_trajectory(out / "trajectory.csv", result.trajectory.t, result.trajectory.q))
    info = summary(result)
    (out / "summary.json").write_text(json.dumps(info, indent=1))
    if not report:
        return [*written, out / "summary.json"]
    pngs = {"overlay.png": _overlay_png(result, observation, gripper), "funnel.png": _funnel_png(result)}
    for name, data in pngs.items():
        (out / name).write_bytes(data)
    (out / "report.html").write_text(_html(result, gripper, info, pngs))
    return [*written, out / "summary.json", *(out / n for n in pngs), out / "report.html"]


def _figure_bytes(fig) -> bytes:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100, bbox_inches="tight")
    return buffer.getvalue()


def _overlay_png(result: PlanResult, obs: Observation, gripper: GripperModel) -> bytes:
    """The RGB image with the object points and the best survivors projected onto it (chosen in blue)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    H, W = obs.depth.shape
    fig, ax = plt.subplots(figsize=(W / 100, H / 100))
    ax.imshow(obs.rgb)
    plane = None if result.support is None else result.support.plane
    if plane is not None:  # the scene points on the support plane
        s = result.scene_points
        s = s[np.abs(s @ plane[:3] + plane[3]) < result.config.support.tolerance]
        ax.scatter(*project_points(obs.K, s).T, s=2.0, c="tab:cyan", alpha=0.25, linewidths=0)
    if len(result.object_points):
        ax.scatter(*project_points(obs.K, result.object_points).T, s=0.3, c="yellow")
    drawn = result.ranking[: DRAWN_GRASPS["png"]]
    for rank, edges in reversed(list(enumerate(_outlines_in_camera(result, gripper, drawn)))):
        ax.add_collection(LineCollection(project_points(obs.K, edges), colors="tab:blue" if rank == 0 else "lime",
                                         linewidths=1.5 if rank == 0 else 0.6))
    ax.set_xlim(0, W)
    ax.set_ylim(H, 0)
    ax.set_axis_off()
    support = "" if result.support is None else f"; support plane: {result.support.source} (cyan)"
    ax.set_title(f"{len(result.ranking)} grasps survive; best {len(drawn)} drawn, chosen in blue{support}",
                 fontsize=8)
    data = _figure_bytes(fig)
    plt.close(fig)
    return data


def _funnel_png(result: PlanResult) -> bytes:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = ["candidates", *(f"grasps_{k}" for k in result.stage_masks)]
    values = [result.counts[n] for n in names]
    stages = list(result.timings_ms)
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.2))
    a.barh(names[::-1], values[::-1], color="tab:green")
    for y, v in enumerate(values[::-1]):
        a.text(v, y, f" {v}", va="center", fontsize=8)
    a.set_title("grasps left after each stage", fontsize=9)
    b.barh(stages[::-1], [result.timings_ms[s] for s in stages[::-1]], color="tab:orange")
    b.set_xlabel("ms")
    b.set_title(f"stage timings (total {sum(result.timings_ms.values()):.0f} ms)", fontsize=9)
    for ax in (a, b):
        ax.tick_params(labelsize=7)
    data = _figure_bytes(fig)
    plt.close(fig)
    return data


def _html(result: PlanResult, gripper: GripperModel, info: dict, pngs: dict) -> str:
    rng = np.random.default_rng(0)
    scene = result.scene_points
    if len(scene) > VIEWER_POINTS:
        scene = scene[rng.choice(len(scene), VIEWER_POINTS, replace=False)]
    drawn = result.ranking[: DRAWN_GRASPS["html"]]
    data = {"scene": np.round(scene, 4).tolist(), "object": np.round(result.object_points, 4).tolist(),
            "grasps": [np.round(e, 4).tolist() for e in _outlines_in_camera(result, gripper, drawn)]}
    rows = "".join(f"<tr><td>{html.escape(k)}</td><td>{v}</td></tr>" for k, v in result.counts.items())
    times = "".join(f"<tr><td>{html.escape(k)}</td><td>{v:.1f}</td></tr>" for k, v in result.timings_ms.items())
    images = "".join(f'<img src="data:image/png;base64,{base64.b64encode(b).decode()}" alt="{n}">'
                     for n, b in pngs.items())
    chosen = html.escape(json.dumps(info["chosen"], indent=1)) if info["chosen"] else "no grasp survived"
    return _PAGE.format(rows=rows, times=times, images=images, chosen=chosen, data=json.dumps(data))


_PAGE = """<!doctype html><html><head><meta charset="utf-8"><title>selgrasp plan</title><style>
body{{font-family:sans-serif;margin:1em;max-width:1100px}} table{{border-collapse:collapse;margin:0 1em 1em 0;
display:inline-table}} td{{border:1px solid #ccc;padding:2px 8px;font-size:13px}} img{{max-width:100%;display:block;
margin:.5em 0}} canvas{{border:1px solid #999;cursor:grab}} pre{{font-size:11px;background:#f4f4f4;padding:.5em}}
</style></head><body><h2>selgrasp plan</h2>
<p>Drag to rotate, wheel to zoom. Grey: downsampled scene cloud; red: the object; green: the best surviving
grasps (blue: chosen). Camera frame, metres.</p><canvas id="view" width="900" height="600"></canvas>
<h3>Funnel and timings</h3><table>{rows}</table><table><tr><td>stage</td><td>ms</td></tr>{times}</table>
{images}<h3>Chosen grasp</h3><pre>{chosen}</pre>
<script>
const D={data};
const cv=document.getElementById("view"),cx=cv.getContext("2d");
let yaw=0,pitch=0,zoom=1,drag=null;
const all=D.scene.concat(D.object);const c=[0,1,2].map(k=>all.reduce((s,p)=>s+p[k],0)/Math.max(all.length,1));
function proj(p){{const x=p[0]-c[0],y=p[1]-c[1],z=p[2]-c[2];
 const x1=Math.cos(yaw)*x+Math.sin(yaw)*z,z1=-Math.sin(yaw)*x+Math.cos(yaw)*z;
 const y2=Math.cos(pitch)*y-Math.sin(pitch)*z1,z2=Math.sin(pitch)*y+Math.cos(pitch)*z1;
 const f=1400*zoom/(1+1.5*z2);return [450+f*x1,300+f*y2];}}
function draw(){{cx.clearRect(0,0,900,600);
 cx.fillStyle="#999";for(const p of D.scene){{const q=proj(p);cx.fillRect(q[0],q[1],1.5,1.5);}}
 cx.fillStyle="#d22";for(const p of D.object){{const q=proj(p);cx.fillRect(q[0],q[1],2,2);}}
 D.grasps.slice().reverse().forEach((g,i)=>{{const best=i==D.grasps.length-1;cx.strokeStyle=best?"#15f":"#2a2";
  cx.lineWidth=best?2:0.7;cx.beginPath();for(const e of g){{const a=proj(e[0]),b=proj(e[1]);cx.moveTo(a[0],a[1]);
  cx.lineTo(b[0],b[1]);}}cx.stroke();}});}}
cv.onmousedown=e=>drag=[e.clientX,e.clientY];window.onmouseup=()=>drag=null;
window.onmousemove=e=>{{if(!drag)return;yaw+=(e.clientX-drag[0])*0.01;pitch+=(e.clientY-drag[1])*0.01;
 drag=[e.clientX,e.clientY];draw();}};
cv.onwheel=e=>{{e.preventDefault();zoom*=e.deltaY<0?1.1:0.9;draw();}};draw();
</script></body></html>
"""


def write_demo_outputs(out_dir, demo, gripper: GripperModel) -> list[Path]:
    """``selgrasp demo``'s files: the plan's (``write_outputs``; none when the segmenter found no object),
    result.json, camera_rgb/depth/mask.png and one PNG per execution frame (seen from the side)."""
    from PIL import Image

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = [] if demo.plan is None else write_outputs(out, demo.plan, demo.observation, gripper)
    obs = demo.observation
    depth = obs.depth / max(float(obs.depth.max()), 1e-6)
    images = {"camera_rgb.png": obs.rgb, "camera_depth.png": (255 * (1 - depth) * (obs.depth > 0)).astype(np.uint8),
              "camera_mask.png": (255 * obs.mask).astype(np.uint8)}
    images.update({f"execution_{k}_{name}.png": rgb for k, (name, rgb) in enumerate(demo.frames)})
    for name, array in images.items():
        Image.fromarray(array).save(out / name)
        written.append(out / name)
    plan_timings = {} if demo.plan is None else demo.plan.timings_ms
    result = {"object": demo.object, "variant": demo.variant, "success": demo.success, "reason": demo.reason,
              "chosen": demo.chosen, "segmentation": demo.segmentation,
              "counts": {} if demo.plan is None else demo.plan.counts,
              "path_rejections": {} if demo.plan is None else demo.plan.path_rejections,
              "timings_ms": {k: round(v, 3) for k, v in {"segmentation": demo.segmentation_ms, **plan_timings}.items()},
              "versions": package_versions()}
    (out / "result.json").write_text(json.dumps(result, indent=1))
    return [*written, out / "result.json"]
