"""The machine-readable files a plan writes, from plain arrays (no JAX: the CLI's ``--server`` mode writes them
too): ``grasps.npz`` and ``trajectory.csv``."""

from __future__ import annotations

from pathlib import Path

import numpy as np

TRAJECTORY_HEADER = "t_s,q1_rad,q2_rad,q3_rad,q4_rad,q5_rad,q6_rad"
PLAN_FILES = ("grasps.npz", "object_points.npy", "scene_points.npy", "trajectory.csv", "summary.json", "overlay.png",
              "funnel.png", "report.html")  # what selgrasp plan writes (report.write_outputs)
DEMO_FILES = (*PLAN_FILES, "result.json", "camera_*.png", "execution_*.png")  # and selgrasp demo
EXAMPLE_FILES = ("rgb.png", "depth.png", "mask.png", "intrinsics.json", "joints.json", "camera_pose.json",
                 "config.yaml")  # selgrasp example (sim.synthetic.write_example)
EVAL_FILES = ("eval.json", "scenes.json", "*.png", "ap.json")  # selgrasp eval-generator, eval-segmenter


def write_grasps(path: Path, poses, widths, scores, valid, collision_free, ik_ok=None) -> Path:
    """``grasps.npz``: every candidate's camera-frame pose ``(G, 4, 4)`` m, width ``(G,)`` m, score, and
    ``(G,)`` bool flags (``ik_ok`` only with a robot pose)."""
    arrays = {"poses": poses, "widths": widths, "scores": scores, "valid": valid, "collision_free": collision_free}
    if ik_ok is not None:
        arrays["ik_ok"] = ik_ok
    np.savez(path, **arrays)
    return path


def write_trajectory(path: Path, t, q) -> Path:
    """``trajectory.csv``: one row per sample, time ``t (T,)`` s and joints ``q (T, 6)`` rad."""
    np.savetxt(path, np.column_stack([t, q]), delimiter=",", fmt="%.6f", header=TRAJECTORY_HEADER, comments="")
    return path
