"""``python -m autopilot``: see :mod:`autopilot.cli`.

The cyclic garbage collector is off while the modules load (issue 15, start-up): they
make little garbage, and its passes over what they make are a few per cent of the start.
:func:`mavlink_dialect.event_loop.run` freezes what start-up made.
"""

import gc
import sys

gc.disable()
from autopilot.cli import main  # noqa: E402 - after the collector is off

gc.enable()
sys.exit(main())
