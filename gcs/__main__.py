"""``python -m gcs``: see :mod:`gcs.cli`.

``gcs fly`` leaves without the interpreter's teardown (issue 15, start-up and stop: freeing
numpy and every module took 10-15 ms after the summary was out): once the command has
returned, its children stopped and its files closed, the exit handlers run and the output
is flushed, then the process exits with the command's code.  Every other command exits
as usual.
"""

import atexit
import os
import sys

from gcs.cli import main

code = main(fork_start=True)
if sys.argv[1:2] == ["fly"]:
    atexit._run_exitfuncs()
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except OSError:  # a closed pipe: reported as the interpreter does, at its exit
        sys.exit(code)
    os._exit(code)
sys.exit(code)
