"""``python -m sitl``: see :mod:`sitl.cli`.

``sitl serve`` (the simulator every stack starts) loads its modules with the cyclic garbage
collector off (issue 15, start-up): they make little garbage, and the collector's passes
over what they make are about 5 % of the simulator's start.  It is on again before the
command runs.
"""

import gc
import sys

gc.disable()
from sitl.cli import main  # noqa: E402 - after the collector is off

if sys.argv[1:2] == ["serve"] and not {"-h", "--help"} & set(sys.argv):
    import sitl.server  # noqa: E402, F401 - what run_serve imports, loaded here
gc.enable()
sys.exit(main())
