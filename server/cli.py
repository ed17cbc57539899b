"""The `catheter` command line: one entry point, sub-commands imported lazily.

Each sub-command lives in ``server/commands/<name>.py`` and exposes ``register(parser)``
and ``run(args) -> int``. Importing lazily keeps `catheter collect` free of torch's import
cost and lets each command own its arguments.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

COMMANDS: dict[str, tuple[str, str]] = {
    "collect": ("server.commands.collect", "collect a dataset through the rig session"),
    "import": ("server.commands.import_csv", "import a CSV recorded elsewhere as a dataset"),
    "train": ("server.commands.train", "train a model from a dataset"),
    "evaluate": ("server.commands.evaluate", "evaluate models on held-out data (Fig. 5)"),
    "experiment": ("server.commands.experiment", "run Exp 1 or Exp 2 (Tables I and II)"),
    "serve": ("server.commands.serve", "start the operator console"),
    "emulate": ("server.commands.emulate", "run the simulated rig on a pty, in real time"),
    "rig-check": ("server.commands.rig_check", "check a rig: vent, pressure steps, leak, "
                  "stage, camera, serial"),
    "calibrate": ("server.commands.calibrate", "calibrate the camera from a chessboard"),
}


def build_parser(argv: list[str]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="catheter", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    chosen = next((a for a in argv if a in COMMANDS), None)
    for name, (module_name, help_text) in COMMANDS.items():
        sp = sub.add_parser(name, help=help_text)
        if name == chosen:
            module = importlib.import_module(module_name)
            module.register(sp)
            sp.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser(argv).parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname)s %(name)s: %(message)s",
    )
    from hardware.errors import ConsoleError

    try:
        return int(args._run(args) or 0)
    except ConsoleError as e:
        print(f"catheter {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"catheter {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
