"""COCO average precision of instance masks and boxes on a ``make-dataset`` split (pycocotools: the ``torch``
extra).

    ap = coco_ap("data/seg", "val", segment_split(segmenter, "data/seg", "val"))
    # {"mask_ap", "mask_ap50", "box_ap", "box_ap50", "per_class": {name: mask_ap}}, fractions in [0, 1]
"""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import numpy as np
from PIL import Image

from .coco import split_path
from .protocol import Instances


def segment_split(segmenter, data, split: str = "val") -> dict[int, Instances]:
    """``{image_id: Instances}``: ``segmenter``'s answer for every image of ``data/<split>.json``."""
    coco = json.loads(split_path(data, split).read_text())
    return {im["id"]: segmenter(np.array(Image.open(Path(data) / im["file_name"]).convert("RGB")))
            for im in coco["images"]}


def coco_ap(data, split: str, detections: dict[int, Instances]) -> dict:
    """AP@[.5:.95] and AP50 of ``detections`` (per image id; labels are category names) against the split's
    annotations, for masks and boxes, and the mask AP per category that the split holds."""
    from pycocotools import mask as mask_utils
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    with contextlib.redirect_stdout(io.StringIO()):
        truth = COCO(str(split_path(data, split)))
    ids = {c["name"]: c["id"] for c in truth.dataset["categories"]}
    results = []
    for image_id, found in detections.items():
        for mask, box, label, score in zip(*found, strict=True):
            if label not in ids:
                raise ValueError(f"detections: label {label!r} is not a category of the split ({sorted(ids)})")
            encoded = mask_utils.encode(np.asfortranarray(mask.astype(np.uint8)))
            encoded["counts"] = encoded["counts"].decode()
            x0, y0, x1, y1 = (float(v) for v in box)
            results.append(dict(image_id=int(image_id), category_id=ids[label], segmentation=encoded,
                                bbox=[x0, y0, x1 - x0 + 1, y1 - y0 + 1], score=float(score)))
    present = {a["category_id"] for a in truth.dataset["annotations"]}
    names = {i: n for n, i in ids.items() if i in present}
    out = {"mask_ap": 0.0, "mask_ap50": 0.0, "box_ap": 0.0, "box_ap50": 0.0,
           "per_class": dict.fromkeys(names.values(), 0.0)}
    if not results:
        return out
    with contextlib.redirect_stdout(io.StringIO()):
        found = truth.loadRes(results)
        for kind, prefix in (("segm", "mask"), ("bbox", "box")):
            evaluation = COCOeval(truth, found, kind)
            evaluation.params.imgIds = sorted(detections)
            evaluation.evaluate()
            evaluation.accumulate()
            evaluation.summarize()
            out[f"{prefix}_ap"], out[f"{prefix}_ap50"] = (max(float(v), 0.0) for v in evaluation.stats[:2])
            if kind == "segm":  # precision[T, R, K, area "all", max detections 100]
                precision = evaluation.eval["precision"][:, :, :, 0, -1]
                for k, cat in enumerate(evaluation.params.catIds):
                    p = precision[:, :, k]
                    if cat in names:
                        out["per_class"][names[cat]] = float(p[p > -1].mean()) if np.any(p > -1) else 0.0
    return out
