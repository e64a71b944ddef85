"""The naive Warp kernel the engine is measured against (benchmarks only): one thread per grasp x point pair,
the signed distance of every pair from the same grids, no culling, no early exit, a hit flag set by any
thread of the grasp. ``prepare(gripper, device)(poses, widths, points)`` copies the inputs to the device once
and returns the timed call: launch, then the ``(G,)`` verdicts back to the host."""

from __future__ import annotations

import numpy as np
import warp as wp

from selgrasp.kernels._collision_warp import Gripper, finger_origin, gripper_distance, to_grasp
from selgrasp.kernels.collision import _warp_gripper


@wp.kernel
def collide_pairs(poses: wp.array(dtype=wp.mat44), widths: wp.array(dtype=float), points: wp.array(dtype=wp.vec3),
                  grip: Gripper, margin: float, hit: wp.array(dtype=wp.int32)):
    g, n = wp.tid()
    offset = finger_origin(grip.table, grip.max_width, widths[g])
    d = gripper_distance(grip.fixed, grip.fixed_origin, grip.fixed_h, grip.finger, grip.finger_origin, grip.finger_h,
                         offset, to_grasp(poses[g], points[n]))
    if d < margin:
        hit[g] = 1  # every writer writes 1: a plain store is the flag


def prepare(gripper, device: str):
    grip = _warp_gripper(gripper, device).grip  # the engine's own grids, on the device

    def resident(P, W, X):
        poses = wp.array(np.asarray(P, np.float32), dtype=wp.mat44, device=device)
        widths = wp.array(np.asarray(W, np.float32), dtype=float, device=device)
        points = wp.array(np.asarray(X, np.float32), dtype=wp.vec3, device=device)
        hit = wp.zeros(len(P), dtype=wp.int32, device=device)

        def run():
            hit.zero_()
            wp.launch(collide_pairs, dim=(len(P), len(X)), inputs=[poses, widths, points, grip, 0.0], outputs=[hit],
                      device=device)
            return hit.numpy().astype(bool)

        return run

    return resident
