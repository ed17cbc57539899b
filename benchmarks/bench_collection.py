"""Wall time of the whole simulated collection (2,586 samples, every frame rendered and tracked).

The baseline is the real rig, which takes the protocol's own duration (0.5 s a sample plus the
settling rests); the ratio says how much faster than real time the simulated bench collects.
Goal: at most 30 s on the 2-core development machine.
"""

from __future__ import annotations

import time

from hardware.collect import CollectionProtocol, collect_dataset
from hardware.session import RigConfig, open_session


def main() -> None:
    protocol = CollectionProtocol()
    started = time.perf_counter()
    with open_session(RigConfig(seed=0)) as session:
        dataset = collect_dataset(session, protocol, seed=0)
        virtual_s = session.now_s()
    wall_s = time.perf_counter() - started
    print(f"samples: {dataset.n_samples} (every frame rendered and tracked)")
    print(f"simulated collection wall time: {wall_s:.1f} s (goal <= 30 s)")
    print(f"real-rig duration of the same protocol: {virtual_s:.0f} s")
    print(f"ratio real time / simulated: {virtual_s / wall_s:.0f}x")
    print(f"per sample: {1e3 * wall_s / dataset.n_samples:.2f} ms")


if __name__ == "__main__":
    main()
