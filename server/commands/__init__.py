"""Sub-commands of the `catheter` CLI (see server/cli.py)."""
