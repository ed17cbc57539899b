"""Pressure steps on the firmware in simavr, beside the emulator, on the same chamber model.

    .venv/bin/python -m benchmarks.firmware_step [--seed N] [--hold-s S]

Both chambers step from vented (0 kPa) to 25 / 40 kPa, then to 10 / 20 kPa. The firmware in
simavr regulates the harness's chamber model (the Python plant's pump, leak and vent
figures, default_plant.json) through its step pins; the emulator (hardware.firmware, ticked)
takes the same PSETs and a TICK 10 per sample, and its plant (hardware.plant.SimulatedPlant)
runs the same pump, leak and vent figures under the plant's own SyringePump loop. Metrics
come from the true chamber pressures sampled every 10 ms of simulated time:

- rise time: 10 % to 90 % of the step;
- overshoot: the peak beyond the target, in % of the step;
- steady error: mean(pressure) - target over the last second of the hold;
- the firmware's control-loop period (mean, min, max, standard deviation) and its longest
  step, timed on the loop pin by the harness in simulated cycles, and the RAM the stack
  never reached.

Simulated time, not wall time: the numbers do not depend on how busy the host is.
"""

from __future__ import annotations

import argparse
import csv
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from hardware.firmware import FirmwareEmulator
from hardware.limits import SafetyLimits
from hardware.plant import SimulatedPlant
from hardware.plant.config import load_plant_config
from hardware.protocol import Reply, Request, next_seq
from hardware.simavr import LineLink, SimulatedUno, build, missing_toolchain
from hardware.stage import LinearStage, StageConfig

STEPS_KPA = ((25.0, 40.0), (10.0, 20.0))
SAMPLE_S = 0.01


@dataclass(frozen=True)
class StepMetrics:
    rise_s: float
    overshoot_pct: float
    steady_error_kpa: float


def step_metrics(t_s: np.ndarray, p_kpa: np.ndarray, start_kpa: float, target_kpa: float,
                 t0_s: float, hold_s: float) -> StepMetrics:
    """Metrics of one chamber's step that began at `t0_s` and was held for `hold_s`."""
    window = (t_s >= t0_s) & (t_s < t0_s + hold_s)
    t, p = t_s[window] - t0_s, p_kpa[window]
    step = target_kpa - start_kpa
    progress = (p - start_kpa) / step
    rise = t[np.argmax(progress >= 0.9)] - t[np.argmax(progress >= 0.1)]
    peak = (p.max() - target_kpa) if step > 0 else (target_kpa - p.min())
    steady = p[t >= hold_s - 1.0].mean() - target_kpa
    return StepMetrics(float(rise), float(max(peak, 0.0) / abs(step) * 100.0), float(steady))


def firmware_run(seed: int, hold_s: float) -> tuple[list[list[StepMetrics]], dict[str, float]]:
    """Both steps on the firmware in simavr; per step, per chamber metrics; loop timing."""
    elf, harness = build()
    with tempfile.TemporaryDirectory() as tmp:
        trace = Path(tmp) / "trace.csv"
        with SimulatedUno(elf, harness, seed=seed, trace_path=trace) as board:
            link = LineLink(board.port or "")
            starts = []
            for targets in STEPS_KPA:
                link.values("PSET", *(f"{q:.3f}" for q in targets))
                starts.append(board.state().time_s)
                board.wait_simulated(hold_s, keepalive=link)
            link.values("VENT")
            stats = board.loop_stats()
            link.close()
        with trace.open() as f:
            rows = np.array([[float(x) for x in row] for row in list(csv.reader(f))[1:]])
    t_s, pressures, valve_open = rows[:, 0], rows[:, 1:3], rows[:, 3]
    starts[0] = float(t_s[np.argmax(valve_open < 0.5)])  # the first PSET closes the valves
    return _metrics(t_s, pressures, starts, hold_s), stats


def emulator_run(seed: int, hold_s: float) -> list[list[StepMetrics]]:
    """The same steps on the emulator (hardware.firmware) and its plant, through the protocol:
    PSET, then a TICK 10 per sample."""
    firmware = FirmwareEmulator(SimulatedPlant(load_plant_config(), seed),
                                LinearStage(StageConfig()), SafetyLimits())  # ticked clock
    seq = 0

    def send(verb: str, *args: str) -> None:
        nonlocal seq
        seq = next_seq(seq)
        reply = Reply.decode(firmware.respond(Request(seq, verb, args).encode()))
        if not reply.ok:
            raise RuntimeError(f"the emulator refused {verb}: {reply.message}")

    t, samples, starts = 0.0, [], []
    for targets in STEPS_KPA:
        send("PSET", *(f"{q:.3f}" for q in targets))
        starts.append(t)
        for _ in range(round(hold_s / SAMPLE_S)):
            send("TICK", str(round(SAMPLE_S * 1000)))
            t += SAMPLE_S
            samples.append((t, *firmware.plant.true_pressures_kpa()))
    rows = np.array(samples)
    return _metrics(rows[:, 0], rows[:, 1:3], starts, hold_s)


def _metrics(t_s: np.ndarray, pressures: np.ndarray, starts: Sequence[float],
             hold_s: float) -> list[list[StepMetrics]]:
    out, before = [], (0.0, 0.0)
    for targets, t0 in zip(STEPS_KPA, starts, strict=True):
        out.append([step_metrics(t_s, pressures[:, c], before[c], targets[c], t0, hold_s)
                    for c in range(2)])
        before = targets
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--hold-s", type=float, default=4.0)
    args = parser.parse_args(argv)
    reason = missing_toolchain()
    if reason:
        print(f"skipped: the firmware in simavr needs {reason}")
        return 0
    firmware, stats = firmware_run(args.seed, args.hold_s)
    emulator = emulator_run(args.seed, args.hold_s)
    print("| step | chamber | rise s (firmware / emulator) | overshoot % | steady error kPa |")
    print("|---|---|---|---|---|")
    before = (0.0, 0.0)
    for i, targets in enumerate(STEPS_KPA):
        for c in range(2):
            f, p = firmware[i][c], emulator[i][c]
            print(f"| {before[c]:g} -> {targets[c]:g} kPa | {c + 1} | {f.rise_s:.2f} / "
                  f"{p.rise_s:.2f} | {f.overshoot_pct:.1f} / {p.overshoot_pct:.1f} | "
                  f"{f.steady_error_kpa:+.3f} / {p.steady_error_kpa:+.3f} |")
        before = targets
    print(f"control loop (firmware): period mean {stats['period_mean_us']:.3f} us, "
          f"min {stats['period_min_us']:.3f}, max {stats['period_max_us']:.3f}, "
          f"std {stats['period_std_us']:.3f} us over {stats['periods']:.0f} periods; "
          f"longest step {stats['busy_max_us']:.0f} us; untouched RAM (stack margin) "
          f"{stats['stack_free_bytes']:.0f} bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
