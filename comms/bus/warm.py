"""Imported by the role server only (``comms.bus.spawn``): the policy of the run's configuration
(the file named in ``MRTA_WARM_CONFIG``) takes one large turn there, so that what it loads at its
first large turn (numba's kernels, SciPy's solver: more than a second of CPU per hub at 10/100) is
loaded once, in the server, for every role forked from it. Each hub still warms itself
(:func:`agents.setup.warm`), which then finds it all loaded, and says what failed if anything did:
an error here must not stop the server."""

import os

from agents import registry, setup
from comms.bus.spawn import WARM_CONFIG

if os.environ.get(WARM_CONFIG):
    try:
        setup.warm(registry.load_config(os.environ[WARM_CONFIG]), 1)
    except Exception:  # noqa: BLE001 - only an optimisation: each hub warms again, and says what failed
        pass
