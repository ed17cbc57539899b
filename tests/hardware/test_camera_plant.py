"""The tracker against the plant's own true tip pose (the issue's acceptance check).

Kept apart from test_camera_tracker.py, which uses known shapes only, so that a plant
change shows up here and not as a tracker failure.
"""

from __future__ import annotations

import numpy as np

from hardware.bench import plant_tracking_errors


def test_tracked_pose_matches_the_plant_tip_pose():
    position_mm, theta_deg = plant_tracking_errors(n_poses=30, seed=17)
    assert np.mean(position_mm) <= 0.3
    assert np.mean(theta_deg) <= 1.0
