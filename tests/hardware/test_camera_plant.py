"""The tracker against the plant's own true tip pose (the issue's acceptance check).

Kept apart from test_camera_tracker.py, which uses known shapes only, so that a plant
change shows up here and not as a tracker failure.
"""

from __future__ import annotations

import numpy as np

from hardware.camera import MarkerTracker
from hardware.camera.simulated import SimulatedCamera
from hardware.plant import SimulatedPlant, load_plant_config

N_POSES = 30


def test_tracked_pose_matches_the_plant_tip_pose():
    seed_plant, seed_camera, seed_inputs = np.random.SeedSequence(17).spawn(3)
    plant = SimulatedPlant(load_plant_config(None), seed_plant)
    camera = SimulatedCamera(plant.backbone_mm, seed=seed_camera)
    tracker = MarkerTracker(camera.calibrate())
    rng = np.random.default_rng(seed_inputs)
    position_mm, theta_deg = [], []
    for _ in range(N_POSES):
        plant.set_pressure_targets_kpa(rng.uniform(0.0, 60.0, 2))
        plant.set_stage_carriage_mm(float(rng.uniform(-5.0, 40.0)))
        plant.step(3.0)
        truth = plant.tip_pose()
        pose = tracker.track(camera.read())
        position_mm.append(pose.position_error_mm(truth))
        theta_deg.append(abs((pose.theta_deg - truth.theta_deg + 180.0) % 360.0 - 180.0))
    assert np.mean(position_mm) <= 0.3
    assert np.mean(theta_deg) <= 1.0
