"""How a simulated grasp ends: one name per outcome for the grasp trials (``trials``), the data they label
(``grasp_data.REASONS``: the index each shard stores) and the printer demo (``demo``), and the one verdict on
an object the hand has taken away."""

from __future__ import annotations

import enum

import numpy as np

MAX_SLIP, MAX_TILT = 0.05, np.radians(15.0)  # m, rad: an object that moved more in the hand has slipped


class Outcome(enum.StrEnum):
    """A trial's or a demo run's reason; the value is what records and reports say."""

    HELD = "held"  # both pads on it, moved less than MAX_SLIP / MAX_TILT in the hand (and carried out)
    DROPPED = "dropped"  # a pad came off it
    SLIPPED = "slipped"  # held, but it moved more than MAX_SLIP or turned more than MAX_TILT in the hand
    # the grasp trials (trials, mjx_trials) and the data they label (grasp_data)
    COLLISION_AT_PREGRASP = "collision at pre-grasp"
    HIT_THE_PRINTER = "hit the printer"  # the hand, on the way in or screened against the bed
    NOTHING_GRASPED = "nothing grasped"
    UNREACHABLE = "unreachable"  # grasp data: the demo's arm could not take the hand there (no trial)
    # the printer demo (demo, ablation)
    NOT_LIFTED_OUT = "not lifted out"  # held, but touching the printer or still inside it
    ROBOT_HIT_THE_PRINTER = "robot hit the printer"
    NO_GRASP_SURVIVED = "no grasp survived"
    NO_IK_SOLUTION = "no IK solution"
    NO_SAFE_PATH = "no safe path"
    NO_RETREAT_PATH = "no retreat path"
    OBJECT_NOT_FOUND = "object not found"
    NO_VIEWING_POSE = "no viewing pose"
    PLANNED = "planned"  # run_demo(execute=False): planned, not executed
    ERROR = "error"  # a trial that raised (its record says the exception)


# the reasons a demo run (a cell trial) can give, and those of a grasp trial in the order grasp_data's shards
# index them (never reorder: the shards on disk store the index)
DEMO_OUTCOMES = (Outcome.HELD, Outcome.DROPPED, Outcome.SLIPPED, Outcome.NOT_LIFTED_OUT, Outcome.ROBOT_HIT_THE_PRINTER,
                 Outcome.NO_GRASP_SURVIVED, Outcome.NO_IK_SOLUTION, Outcome.NO_SAFE_PATH, Outcome.NO_RETREAT_PATH,
                 Outcome.OBJECT_NOT_FOUND)
TRIAL_OUTCOMES = (Outcome.HELD, Outcome.COLLISION_AT_PREGRASP, Outcome.HIT_THE_PRINTER, Outcome.NOTHING_GRASPED,
                  Outcome.DROPPED, Outcome.SLIPPED, Outcome.UNREACHABLE)


def verdict(held: bool, slip: float, tilt: float, carried: bool = True, max_slip: float = MAX_SLIP,
            max_tilt: float = MAX_TILT) -> Outcome:
    """The end of a grasp whose hand has lifted the object (and, in the demo, taken it out): ``held`` by both
    pads, moved ``slip`` m and turned ``tilt`` rad in the hand since the fingers closed (``cell.in_hand_motion``)
    against ``max_slip`` m and ``max_tilt`` rad, ``carried`` away touching nothing but the robot."""
    if not held:
        return Outcome.DROPPED
    if slip > max_slip or tilt > max_tilt:
        return Outcome.SLIPPED
    return Outcome.HELD if carried else Outcome.NOT_LIFTED_OUT
