"""Render + track time per simulated camera frame, and the tracker's accuracy on those frames
(known shapes, then the plant's own shapes against its true tip pose).

The collection renders and tracks one frame per sample (2,586 of them) inside a 30 s budget
that the plant and the serial link share, so a frame should cost well under 8 ms. The
baseline is a naive tracker that thresholds, opens and searches the whole full-resolution
frame; ours searches a half-size frame and refines in small full-resolution windows. Both
see the same frames and must agree, so the ratio compares equal work.
"""

from __future__ import annotations

import math
import time

import cv2
import numpy as np

from hardware.bench import plant_tracking_errors
from hardware.camera import MarkerTracker
from hardware.camera.simulated import SimulatedCamera, backbone_tip_pose, planar_backbone_mm
from hardware.pose import Pose

N_FRAMES = 300
N_PLANT_POSES = 60
_KERNEL = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))


def naive_track(tracker: MarkerTracker, frame: np.ndarray) -> Pose:
    """The baseline: whole-frame HSV, threshold, opening and contour search per marker."""
    hsv = cv2.cvtColor(frame, cv2.COLOR_BGR2HSV)
    centroids = []
    for name in ("tip", "near_tip"):
        mask = cv2.morphologyEx(tracker.markers.colour(name).mask(hsv), cv2.MORPH_OPEN, _KERNEL)
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        m = cv2.moments(max(contours, key=cv2.contourArea))
        centroids.append((m["m10"] / m["m00"], m["m01"] / m["m00"]))
    (tx, ty), (nx, ny) = tracker.calibration.pixels_to_mm(np.array(centroids))
    return Pose(float(tx), float(ty), math.degrees(math.atan2(ty - ny, tx - nx)))


def main() -> None:
    rng = np.random.default_rng(np.random.SeedSequence(2026))
    shapes = [planar_backbone_mm(rng.uniform(-5.0, 40.0), rng.uniform(-90.0, 90.0, 2))
              for _ in range(N_FRAMES)]
    camera = SimulatedCamera(lambda: shapes[0], seed=np.random.SeedSequence(1))
    started = time.perf_counter()
    tracker = MarkerTracker(camera.calibrate())
    calibrate_s = time.perf_counter() - started

    wall_s: dict[str, list[float]] = {"render": [], "track": [], "naive": []}
    cpu_s: dict[str, list[float]] = {"render": [], "track": [], "naive": []}
    error_mm, error_deg, disagree_mm = [], [], []
    for backbone in shapes:
        stamps = [(time.perf_counter(), time.process_time())]
        frame = camera.render(backbone)
        stamps.append((time.perf_counter(), time.process_time()))
        pose = tracker.track(frame)
        stamps.append((time.perf_counter(), time.process_time()))
        naive = naive_track(tracker, frame)
        stamps.append((time.perf_counter(), time.process_time()))
        for i, phase in enumerate(("render", "track", "naive")):
            wall_s[phase].append(stamps[i + 1][0] - stamps[i][0])
            cpu_s[phase].append(stamps[i + 1][1] - stamps[i][1])
        truth = backbone_tip_pose(backbone)
        error_mm.append(pose.position_error_mm(truth))
        error_deg.append(pose.orientation_error_deg(truth))
        disagree_mm.append(pose.position_error_mm(naive))

    # Wall time shows what the collection waits for; CPU time (all threads) is steadier on a
    # machine that other jobs share.
    wall_ms = {k: 1e3 * float(np.median(v)) for k, v in wall_s.items()}
    cpu_ms = {k: 1e3 * float(np.mean(v)) for k, v in cpu_s.items()}
    both_ms = 1e3 * float(np.median(np.add(wall_s["render"], wall_s["track"])))
    print(f"frames: {N_FRAMES} of {camera.config.width_px}x{camera.config.height_px}, "
          f"calibration from one board frame: {calibrate_s:.2f} s")
    for phase in ("render", "track"):
        print(f"{phase}: {wall_ms[phase]:.2f} ms/frame wall (median), "
              f"{cpu_ms[phase]:.2f} ms CPU (mean)")
    print(f"render + track: {both_ms:.2f} ms/frame wall, {1e3 / both_ms:.0f} frames/s; "
          f"{cpu_ms['render'] + cpu_ms['track']:.2f} ms CPU (goal < 8 ms)")
    naive_ms, track_ms = wall_ms["naive"], wall_ms["track"]
    print(f"baseline full-frame track: {naive_ms:.2f} ms/frame; "
          f"ratio baseline / ours: {naive_ms / track_ms:.1f}x "
          f"(poses agree within {max(disagree_mm):.3f} mm)")
    print(f"tip error: mean {np.mean(error_mm):.3f} mm, max {np.max(error_mm):.3f} mm "
          "(bound: mean <= 0.3)")
    print(f"theta error: mean {np.mean(error_deg):.2f} deg, max {np.max(error_deg):.2f} deg "
          "(bound: mean <= 1)")
    plant_mm, plant_deg = plant_tracking_errors(N_PLANT_POSES, seed=7)
    print(f"plant poses ({N_PLANT_POSES}, random pressures and stage): tip error mean "
          f"{np.mean(plant_mm):.3f} mm, max {np.max(plant_mm):.3f} mm; theta error mean "
          f"{np.mean(plant_deg):.2f} deg, max {np.max(plant_deg):.2f} deg")


if __name__ == "__main__":
    main()
