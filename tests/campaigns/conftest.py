"""Fixtures of the campaign tests: the crashing test FMU and a loopback Dask cluster."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]


@pytest.fixture(scope="session")
def crasher_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Build ``crash_fmu/Crasher`` (FMI 2) with the package's builder; export its path to workers."""
    from fmus.build import build_fmu

    out = tmp_path_factory.mktemp("crasher")
    path = build_fmu("Crasher", 2, out, models_dir=HERE / "crash_fmu")
    os.environ["FLEXLINK_TEST_CRASHER_FMU"] = str(path)
    return path


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="session")
def dask_cluster(crasher_fmu: Path, tmp_path_factory: pytest.TempPathFactory):
    """A real scheduler + one nanny with 2 single-threaded worker processes on 127.0.0.1, started with
    ``--preload campaigns.dask_preload`` as docs/campaigns.md recommends."""
    pytest.importorskip("distributed")
    port = _free_port()
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env["DASK_DISTRIBUTED__SCHEDULER__ALLOWED_FAILURES"] = "0"   # a crashing task -> KilledWorker at once
    logs = tmp_path_factory.mktemp("dask")
    dask = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    sched = subprocess.Popen(dask + ["--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                             env=env, cwd=ROOT, stdout=open(logs / "scheduler.log", "w"), stderr=subprocess.STDOUT)
    worker = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", f"tcp://127.0.0.1:{port}",
                               "--nworkers", "2", "--nthreads", "1", "--no-dashboard", "--host", "127.0.0.1",
                               "--preload", "campaigns.dask_preload"],
                              env=env, cwd=ROOT, stdout=open(logs / "worker.log", "w"), stderr=subprocess.STDOUT)
    address = f"tcp://127.0.0.1:{port}"
    try:
        from distributed import Client

        deadline = time.monotonic() + 60
        while True:
            try:
                with Client(address, timeout=5) as c:
                    c.wait_for_workers(2, timeout=max(1.0, deadline - time.monotonic()))
                break
            except (OSError, TimeoutError):
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
        yield address
    finally:
        try:
            from distributed import Client

            with Client(address, timeout=5) as c:
                c.shutdown()                     # scheduler and workers close cleanly
        except Exception:  # noqa: BLE001
            pass
        for p in (worker, sched):
            if p.poll() is None:
                p.terminate()
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)
