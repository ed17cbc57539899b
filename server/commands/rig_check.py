"""`catheter rig-check`: the first thing a lab runs on a new rig (or on the simulator).

Runs hardware.rig_check through a rig session (the simulated bench by default, the real rig
with --serial-port), prints the pass/fail table with a figure on each row, and saves the
report with the rig's provenance: report.json, report.md and the pressure step responses
as steps.png, in --out. Exits 1 when a check failed.
"""

from __future__ import annotations

import argparse
import json
from datetime import UTC, datetime
from pathlib import Path

from server.commands.collect import rig_config_from_args


def register(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", type=Path, default=None,
                        help="report folder (default data/rig-checks/<UTC time>)")
    parser.add_argument("--keep-latch", action="store_true",
                        help="leave the vent test's e-stop latch set (default: clear it)")
    parser.add_argument("--plant-config", type=Path, default=None,
                        help="plant-config JSON for the simulated bench")
    parser.add_argument("--seed", type=int, default=0, help="seed of the simulated bench")
    parser.add_argument("--serial-port", default=None, help="check the real rig on this port")
    parser.add_argument("--camera", default=None, help="camera index or path (real rig)")
    parser.add_argument("--calibration", type=Path, default=None,
                        help="camera calibration JSON (real rig; catheter calibrate)")


def run(args: argparse.Namespace) -> int:
    from hardware.rig_check import run_rig_check
    from hardware.session import open_session

    started = datetime.now(UTC)
    out = args.out or Path("data/rig-checks") / started.strftime("%Y%m%dT%H%M%SZ")
    with open_session(rig_config_from_args(args)) as session, session.claim("rig-check"):
        report = run_rig_check(session, keep_latch=args.keep_latch)
    out.mkdir(parents=True, exist_ok=True)
    doc = {"started_utc": started.isoformat(timespec="seconds"), **report.to_dict()}
    (out / "report.json").write_text(json.dumps(doc, indent=2), encoding="utf-8")
    table = report.markdown()
    verdict = "every check passed" if report.passed else "some checks FAILED"
    (out / "report.md").write_text(
        f"# Rig check, {doc['started_utc']}\n\nRig: {json.dumps(report.provenance)}\n\n"
        f"{table}\n\nE-stop latch: {report.latch}.\n\n![pressure steps](steps.png)\n",
        encoding="utf-8")
    _plot_steps(report.traces, out / "steps.png")
    print(table)
    print(f"e-stop latch: {report.latch}")
    print(f"{verdict}; report in {out.resolve()}")
    return 0 if report.passed else 1


def _plot_steps(traces: dict[str, list[tuple[float, float]]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.6))
    for name, trace in traces.items():
        ax.plot([t for t, _ in trace], [p for _, p in trace], label=name)
    ax.set_xlabel("time after the step (s)")
    ax.set_ylabel("measured pressure (kPa)")
    ax.set_title("pressure step responses")
    if traces:
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
