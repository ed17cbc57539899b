"""`catheter calibrate`: the camera calibration JSON the rig session reads.

Two steps (docs/camera.md): the lens model from about 15 photos of a chessboard held at
different tilts across the view (``--lens-images``, or live from ``--camera``), or taken from
an earlier calibration (``--lens-from``); then the table homography from one photo of the
board lying flat on the table at ``--origin-mm`` (``--board-image``, or live). It prints both
fits' reprojection errors and writes ``--out``, the file ``calibration_path`` names.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np


def register(parser: argparse.ArgumentParser) -> None:
    lens = parser.add_mutually_exclusive_group()
    lens.add_argument("--lens-images", type=Path, nargs="+", default=None,
                      help="photos of the board at many tilts (step 1)")
    lens.add_argument("--lens-from", type=Path, default=None,
                      help="take the lens model from this calibration JSON instead")
    parser.add_argument("--board-image", type=Path, default=None,
                        help="one photo of the board flat on the table (step 2)")
    parser.add_argument("--camera", default=None,
                        help="camera index, file or stream for live captures")
    parser.add_argument("--lens-frames", type=int, default=15,
                        help="live: frames for the lens fit (move the board between them)")
    parser.add_argument("--interval-s", type=float, default=2.0,
                        help="live: seconds between lens frames")
    parser.add_argument("--cols", type=int, default=11, help="inner corners along world +x")
    parser.add_argument("--rows", type=int, default=8, help="inner corners along world +y")
    parser.add_argument("--square-mm", type=float, default=10.0, help="square size, mm")
    parser.add_argument("--origin-mm", default="5,-35",
                        help="world x,y of the first inner corner on the table, mm")
    parser.add_argument("--out", type=Path, default=Path("calibration.json"))


def run(args: argparse.Namespace) -> int:
    from hardware.camera import BoardSpec, CameraCalibration, calibrate_from_board, calibrate_lens
    from hardware.errors import ConfigError

    try:
        origin = tuple(float(v) for v in args.origin_mm.split(","))
        board = BoardSpec(inner_corners=(args.cols, args.rows), square_mm=args.square_mm,
                          origin_mm=origin)
    except ValueError as e:
        raise ConfigError(f"invalid board: {e}") from e
    if args.lens_from is not None:
        earlier = CameraCalibration.load(args.lens_from)
        camera_matrix, dist_coeffs = earlier.camera_matrix, earlier.dist_coeffs
        print(f"lens model from {args.lens_from}")
    else:
        frames = (_read_images(args.lens_images) if args.lens_images
                  else _live_frames(args, args.lens_frames))
        lens = calibrate_lens(frames, board.inner_corners, board.square_mm)
        camera_matrix, dist_coeffs = lens.camera_matrix, lens.dist_coeffs
        print(f"lens model: board found in {lens.views_used} of {lens.views_given} frames, "
              f"reprojection RMS {lens.rms_px:.3f} px; fx {camera_matrix[0, 0]:.1f}, "
              f"fy {camera_matrix[1, 1]:.1f} px")
    if args.board_image:
        board_frame = next(_read_images([args.board_image]))
    else:
        print(f"lay the board flat on the table, first inner corner at {origin} mm; the "
              f"frame is taken in {args.interval_s:.0f} s", flush=True)
        time.sleep(args.interval_s)
        (board_frame,) = _live_frames(args, 1)
    calibration = calibrate_from_board(board_frame, board, camera_matrix, dist_coeffs)
    calibration.save(args.out)
    print(f"table homography: reprojection RMS {calibration.reprojection_error_px:.3f} px "
          f"over {args.cols * args.rows} corners")
    print(f"written {args.out.resolve()}")
    return 0


def _read_images(paths: list[Path]) -> Iterator[np.ndarray]:
    import cv2

    from hardware.errors import ConfigError

    for path in paths:
        frame = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if frame is None:
            raise ConfigError(f"cannot read image {path}")
        yield frame


def _live_frames(args: argparse.Namespace, count: int) -> list[np.ndarray]:
    from hardware.camera import OpenCVFrameSource
    from hardware.errors import ConfigError

    if args.camera is None:
        raise ConfigError("give images (--lens-images, --board-image) or --camera for live "
                          "captures")
    source = int(args.camera) if str(args.camera).isdigit() else args.camera
    frames = []
    with OpenCVFrameSource(source) as camera:
        for k in range(count):
            if count > 1:
                print(f"frame {k + 1} of {count}: hold the board still", flush=True)
            frames.append(camera.read())
            if k + 1 < count:
                time.sleep(args.interval_s)
    return frames
