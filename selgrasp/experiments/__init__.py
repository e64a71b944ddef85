"""Experiments on the simulator (``selgrasp.sim``) and the pipeline: the printer demo (``demo``) and its
full-cell trials (``cell_trials``), the paper's ablation (``ablation``), grasp data labelled by trials
(``grasp_data``), segmentation datasets (``dataset``) and the generators compared in trials
(``eval_generator``). The CLI's ``demo``, ``ablation``, ``make-grasp-data``, ``make-dataset`` and
``eval-generator`` commands run them.
"""

from .. import sim  # noqa: F401  first: it sets MUJOCO_GL and loads triton before any module here imports MuJoCo
