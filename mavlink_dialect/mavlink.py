"""Generated pymavlink bindings of the ``bounded_attitude`` dialect.

Importing this module generates the bindings if needed (see
:mod:`mavlink_dialect._codegen`) and replaces this stub in :data:`sys.modules`
with the generated module, so ``import mavlink_dialect.mavlink`` and
``from mavlink_dialect import mavlink`` both give the generated module and
pickled messages can be loaded in another process.
"""

import sys

from ._codegen import load

sys.modules[__name__] = load(module_name=__name__)
