"""The firmware fits the Uno: flash under 28 KB (the bootloader keeps its 0.5 KB and a
margin), static RAM leaving room for the stack, and the stack's measured peak inside it."""

from __future__ import annotations

import subprocess
from pathlib import Path

from tests.firmware.rigs import UnoRig

FLASH_BUDGET_BYTES = 28 * 1024
RAM_BYTES = 2048


def section_sizes(elf: Path) -> dict[str, int]:
    out = subprocess.run(["avr-size", "-A", str(elf)], capture_output=True, text=True,
                         check=True).stdout
    sizes = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0].startswith(".") and parts[1].isdigit():
            sizes[parts[0]] = int(parts[1])
    return sizes


def test_flash_and_static_ram_fit(firmware_build: tuple[Path, Path]) -> None:
    elf, _ = firmware_build
    sizes = section_sizes(elf)
    assert sizes[".text"] + sizes[".data"] <= FLASH_BUDGET_BYTES
    static_ram = sizes[".data"] + sizes[".bss"] + sizes.get(".noinit", 0)
    assert static_ram <= RAM_BYTES - 512  # half a KB at least for the stack
    assert elf.with_suffix(".hex").stat().st_size > 0


def test_control_loop_runs_at_a_fixed_rate_and_the_stack_has_room(uno: UnoRig) -> None:
    link = uno.link()
    try:
        link.values("HOME")
        link.values("PSET", "30", "45")  # pumps, stage and serial traffic all at once
        uno.wait(1.5, keepalive=link)
    finally:
        link.close()
    stats = uno.board.loop_stats()
    assert stats["periods"] >= 140
    # simulated time: the period is the timer's, whatever the host's load
    assert abs(stats["period_mean_us"] - 10_000.0) < 0.5
    assert stats["period_min_us"] > 9_950.0 and stats["period_max_us"] < 10_050.0
    assert stats["busy_max_us"] < 3_000.0  # a control step takes well under its period
    assert stats["stack_free_bytes"] > 256
