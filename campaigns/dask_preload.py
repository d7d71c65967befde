"""Dask worker preload: ``dask worker tcp://HOST:PORT --nthreads 1 --preload campaigns.dask_preload``.

Dask imports this module in every worker process before the worker connects, and calls
`dask_setup` with the worker: the worker then limits BLAS to one thread and imports what a campaign
run needs (fmpy, the master, python-control and the control laws: about 2 s) at start-up, so that
the first campaign sent to a new cluster runs at full speed instead of paying the imports inside
its first runs. Without it `DaskExecutor` still warms every worker when a campaign starts.
"""

from __future__ import annotations

from typing import Any

from campaigns.executors import prepare_worker


def dask_setup(worker: Any) -> None:
    """Dask's preload hook (``worker``: the `distributed.Worker` being started; unused)."""
    prepare_worker()
