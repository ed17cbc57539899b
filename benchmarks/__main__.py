"""Run every benchmark module (bench_*.py) in turn, or the ones named on the command line.

Arguments after the names go to the one benchmark named (``python -m benchmarks estop
--quick``); its ``main`` takes them as a list.
"""

from __future__ import annotations

import importlib
import pkgutil
import sys

import benchmarks


def main(argv: list[str]) -> int:
    names = sorted(m.name for m in pkgutil.iter_modules(benchmarks.__path__)
                   if m.name.startswith("bench_"))
    known = set(names) | {n.removeprefix("bench_") for n in names}
    picked = []
    while argv and argv[0] in known:
        picked.append(argv.pop(0))
    chosen = [n for n in names if not picked or n in picked or n.removeprefix("bench_") in picked]
    if argv and len(chosen) != 1:
        print(f"options {argv} need exactly one benchmark named before them", file=sys.stderr)
        return 2
    for name in chosen:
        print(f"== {name}")
        module = importlib.import_module(f"benchmarks.{name}")
        if argv:
            module.main(argv)
        else:
            module.main()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
