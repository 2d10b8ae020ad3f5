"""The leg's geometry and where its joints are for a pair of logged angles.

The lengths are those of the MuJoCo model (`sim_bridge.params.SimParams`: the paper's rig
as simulated; `tests/test_animate.py` checks that they agree). The host never imports the
simulated rig (docs/design.md §1), so they are repeated here.

The picture is the paper's side view: the hip at the origin, up positive, and backward
(+x of the model, the way the belt's propulsion runs) to the left. Both hinges turn about
+y, so a positive angle turns the segment anticlockwise in this view, and an angle of 0
points it straight down.
"""

from __future__ import annotations

import numpy as np

THIGH_M = 0.20  #: hip axis to knee axis, m
SHANK_M = 0.20  #: knee axis to the ankle, m
#: height of the hip axis above the belt's top, m, in each scene the rig offers
HIP_HEIGHT_M: dict[str, float] = {"treadmill": 0.40, "air": 0.65}


def joint_points(hip_deg: np.ndarray, knee_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The knee's and the ankle's positions in the picture, m, hip at (0, 0).

    Args:
        hip_deg, knee_deg: joint angles, degrees, shape (N,); the knee's relative to the thigh.

    Returns:
        (knee, ankle), each (N, 2): x to the right of the picture (forward), y up.
    """
    q1 = np.radians(np.asarray(hip_deg, dtype=np.float64))
    q12 = q1 + np.radians(np.asarray(knee_deg, dtype=np.float64))
    knee = np.stack([THIGH_M * np.sin(q1), -THIGH_M * np.cos(q1)], axis=1)
    ankle = knee + np.stack([SHANK_M * np.sin(q12), -SHANK_M * np.cos(q12)], axis=1)
    return knee, ankle
