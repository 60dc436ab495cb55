"""Imported by the role server only (``comms.deploy.spawn``): the policy of the run's configuration
(``mrta run``'s arguments, in ``MRTA_WARM_ARGS``) takes one large turn there, so that what it loads
at its first large turn (numba's kernels, SciPy's solver: more than a second of CPU per hub at
10/100) is loaded once, in the server, for every role forked from it. The fork server only imports
what it preloads, hence the work at import.

The arguments are read as ``mrta run`` reads them (:func:`comms.flags.run_config`);
what is wrong with them ``mrta run`` says itself (it reads the same ones), so here it only means
that nothing is warmed. What fails while warming
must not stop the server: it is kept in :data:`failed`, which every role forked from the server
writes to its log (each hub warms again, :func:`agents.setup.warm`, and acts on a policy's failure)."""

import contextlib
import io
import json
import os

from agents import setup
from comms.deploy.spawn import WARM_ARGS
from comms.flags import run_config
from world.config import SimulationConfig

failed: str | None = None

if os.environ.get(WARM_ARGS):
    config: SimulationConfig | None
    try:
        with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
            # argparse's complaint (or help), which mrta run prints
            config = run_config(json.loads(os.environ[WARM_ARGS])[1:])
    except (SystemExit, ValueError, OSError):
        config = None
    if config is not None:
        try:
            setup.warm(config, 1)
        except Exception as e:  # noqa: BLE001 - only an optimisation, said in every role's log
            failed = f"{type(e).__name__}: {e}"
