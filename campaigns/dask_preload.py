"""Dask worker preload: ``dask worker tcp://HOST:PORT --nthreads 1 --preload campaigns.dask_preload``.

Dask imports this module in every worker process before the worker connects, and calls
`dask_setup` with the worker: the worker then limits BLAS to one thread and imports what a campaign
run needs (fmpy, the master, python-control and the control laws: about 2 s) at start-up, so that
the first campaign sent to a new cluster runs at full speed instead of paying the imports inside
its first runs. Without it `DaskExecutor` still warms every worker when a campaign starts. A
worker process of a nanny then also dies with its nanny (`dask_setup`).
"""

from __future__ import annotations

import os
from typing import Any

from campaigns.executors import prepare_worker


def dask_setup(worker: Any) -> None:
    """Dask's preload hook (``worker``: the `distributed.Worker` being started).

    A worker process started by a nanny (``dask worker``) also ends within a second when its
    nanny is gone (SIGKILL included), with the run processes it started.
    """
    prepare_worker()
    if getattr(worker, "nanny", None):
        from campaigns.pool import die_with_parent  # noqa: PLC0415

        die_with_parent(os.getppid(), pdeathsig=False)
