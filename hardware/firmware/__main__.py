"""``python -m hardware.firmware``: the standalone simulated rig (see standalone.py)."""

import sys

from hardware.firmware.standalone import main

sys.exit(main())
