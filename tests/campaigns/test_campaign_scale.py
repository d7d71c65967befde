"""Issue 15: compact series, record modes, metrics untouched by storage, fsspec stores, export, lazy
expansion and streamed tables, a Dask cluster whose workers cannot see the client's --out."""

from __future__ import annotations

import csv
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import psutil
import pytest

from campaigns import CampaignSpec, ResultsStore, run_campaign
from campaigns.errors import CampaignSpecError
from campaigns.executors import InlineExecutor, LocalPoolExecutor
from campaigns.library import builtin_names, load_campaign
from campaigns.series import MAX_POINTS, RecordMode, decode, encode
from campaigns.store import comparable
from flexlink.cli import main

ROOT = Path(__file__).resolve().parents[2]
BASE = {"robot": "2dof", "controller": "foc", "duration": 0.3, "move_start": 0.05, "move_duration": 0.2,
        "ss_window": 0.1}


def test_series_codec_is_exact_where_it_must_be_and_float32_elsewhere():
    rng = np.random.default_rng(1)
    t = np.arange(2001) * 0.002
    cols = {"smooth": np.sin(t) * 0.3, "noise": rng.normal(0, 1e-3, t.size), "flag": (t > 1.0).astype(float),
            "count": np.floor(t * 100), "exact64": np.arange(t.size, dtype=np.int64) * 3_000_000_000,
            "offset_tiny": 1000.0 + 1e-9 * np.sin(t), "copy": np.sin(t) * 0.3, "nan": np.full(t.size, np.nan)}
    blob = encode(t, cols, {"k": 1})
    time_, back, head = decode(blob)
    codecs = {c["name"]: c["codec"] for c in head["columns"]}
    assert codecs == {"smooth": "f4", "noise": "f4", "flag": "u1", "count": "i4", "exact64": "i8",
                      "offset_tiny": "f8", "copy": "same", "nan": "f4"}
    assert np.array_equal(time_, t) and head["time"] == {"t0": 0.0, "dt": 0.002} and head["meta"] == {"k": 1}
    for c in ("flag", "count", "exact64", "offset_tiny"):
        assert np.array_equal(back[c], cols[c]), c
    assert np.array_equal(back["copy"], back["smooth"])
    assert np.array_equal(back["smooth"], cols["smooth"].astype(np.float32).astype(np.float64))
    assert np.isnan(back["nan"]).all()
    irregular = np.array([0.0, 0.1, 0.3])
    assert np.array_equal(decode(encode(irregular, {"x": irregular}, {}))[0], irregular)


def test_record_modes_parse_and_refuse():
    assert RecordMode.parse(True).kind == "compact" and RecordMode.parse(False).kind == "metrics-only"
    assert RecordMode.parse("decimated:4").every == 4 and RecordMode.parse(["plant.phi1"]).columns == ("plant.phi1",)
    assert RecordMode.parse(True).step(5001) == 3 and RecordMode.parse(True).step(MAX_POINTS + 1) == 1
    for bad in ("decimated:0", "some", ["phi1"], 3):
        with pytest.raises(CampaignSpecError, match="is not a record mode"):
            CampaignSpec.from_dict({"campaign": {"name": "r", "record": bad}, "base": BASE})


def test_robustness_map_run_is_stored_in_at_most_100_kB_with_its_metrics_unchanged(tmp_path):
    full = load_campaign("robustness-map")
    full.grid = {"controller": ["foc", "ioc57"], "offset": [0.02], "ramp_slope": [0.01], "noise_sigma": [1e-3]}
    rows = {}
    for mode in (True, "metrics-only"):
        full.record = mode
        rows[mode] = run_campaign(full, tmp_path / str(mode), executor=LocalPoolExecutor(2), summarise=False).rows
    assert [comparable(r) for r in rows[True]] == [comparable(r) for r in rows["metrics-only"]]
    for r in rows[True]:
        assert 20_000 < r["series_bytes"] <= 100_000, r["series_bytes"]
        assert (tmp_path / "True" / "runs" / f"{r['run_id']}.flxs").stat().st_size == r["series_bytes"]
    assert all(r["series_bytes"] == 0 for r in rows["metrics-only"])
    assert not list((tmp_path / "metrics-only" / "runs").iterdir())
    series = ResultsStore(tmp_path / "True").load_series(rows[True][0]["run_id"])
    assert len(series.time) == 1667 and series.metadata["every"] == 3 and "law.u_hat1" in series.columns


@pytest.mark.parametrize("name", [n for n in builtin_names() if n != "robustness-map"] + ["robustness-map"])
def test_builtin_metrics_and_verdicts_do_not_depend_on_the_storage(name, tmp_path):
    spec = load_campaign(name, reduced=True)
    spec.summary = ""
    spec.record = True
    compact = run_campaign(spec, tmp_path / "compact", executor=LocalPoolExecutor(2)).rows
    spec.record = "metrics-only"
    bare = run_campaign(spec, tmp_path / "bare", executor=LocalPoolExecutor(2)).rows
    assert [comparable(r) for r in compact] == [comparable(r) for r in bare]
    assert all(r["series_bytes"] > 0 for r in compact if r["status"] in ("ok", "diverged"))


def test_column_and_decimated_modes(tmp_path):
    spec = CampaignSpec.from_dict({"campaign": {"name": "cols", "record": ["plant.phi1", "law.u_hat1"]},
                                   "base": BASE, "grid": {"offset": [0.0]}})
    res = run_campaign(spec, tmp_path / "a", executor=InlineExecutor())
    series = ResultsStore(tmp_path / "a").load_series(res.rows[0]["run_id"])
    assert series.columns == ["plant.phi1", "law.u_hat1"] and len(series.time) == 151
    spec.record = "decimated:10"
    res = run_campaign(spec, tmp_path / "b", executor=InlineExecutor())
    assert len(ResultsStore(tmp_path / "b").load_series(res.rows[0]["run_id"]).time) == 16


def test_fsspec_stores_memory_and_file_urls(tmp_path):
    pytest.importorskip("fsspec")
    spec = CampaignSpec.from_dict({"campaign": {"name": "fs"}, "base": BASE, "grid": {"offset": [0.0, 0.002, 0.004]}})
    ref = [comparable(r) for r in run_campaign(spec, tmp_path / "local", executor=InlineExecutor()).rows]
    # memory:// cannot append: ledger segments; the client writes what the runs send back
    url = f"memory://flexlink-test-{os.getpid()}/fs"
    res = run_campaign(spec, url, executor=LocalPoolExecutor(2))
    assert [comparable(r) for r in res.rows] == ref
    store = ResultsStore(url)
    assert store.location.exists("rows") and not store.location.exists("rows.jsonl")
    assert all(store.load_series(r["run_id"]).time.size == 151 for r in res.rows)
    assert run_campaign(spec, url, executor=LocalPoolExecutor(2)).skipped == 3               # resume
    assert store.repair()["dropped"] == []
    page = main(["campaign", "report", url, "--out", str(tmp_path / "report")])
    assert page == 0 and (tmp_path / "report" / "report.html").is_file()
    # a file:// URL is reachable by every worker: they write the series themselves
    furl = (tmp_path / "shared").as_uri()
    res = run_campaign(spec, furl, executor=LocalPoolExecutor(2))
    assert [comparable(r) for r in res.rows] == ref
    assert len(list((tmp_path / "shared" / "runs").glob("*.flxs"))) == 3


def test_export_parquet_csv_netcdf(tmp_path, capsys):
    import pyarrow.parquet as pq
    from scipy.io import netcdf_file

    spec = CampaignSpec.from_dict({"campaign": {"name": "exp"}, "base": BASE, "grid": {"offset": [0.0, 0.004]}})
    out = tmp_path / "o"
    rows = run_campaign(spec, out, executor=InlineExecutor()).rows
    store = ResultsStore(out)
    first = store.load_series(rows[0]["run_id"])
    for fmt in ("parquet", "csv", "netcdf"):
        assert main(["campaign", "export", str(out), "--format", fmt]) == 0
    paths = capsys.readouterr().out.split()
    table = pq.read_table(paths[0])
    ids = table.column("run_id").to_pylist()
    assert len(ids) == 2 * 151 and list(dict.fromkeys(ids)) == [r["run_id"] for r in rows]
    assert np.array_equal(table.column("time").to_numpy()[:151], first.time)
    assert np.array_equal(table.column("plant.phi1").to_numpy()[:151], first["plant.phi1"])
    with open(paths[1]) as f:
        lines = list(csv.reader(f))
    assert lines[0][:3] == ["run_id", "index", "time"] and len(lines) == 1 + 2 * 151
    with netcdf_file(paths[2], "r", mmap=False) as nc:
        assert nc.variables["plant.phi1"].shape == (2, 151)
        assert np.allclose(nc.variables["plant.phi1"][0], first["plant.phi1"])
        assert list(nc.variables["p.offset"][:]) == [0.0, 0.004]


def test_a_100000_run_campaign_is_expanded_lazily_and_its_tables_streamed(tmp_path):
    from campaigns.runner import tasks_of
    from campaigns.spec import run_limit

    big = {"campaign": {"name": "big"}, "base": {"robot": "1dof", "duration": 0.2},
           "sample": {"method": "random", "n": 100_000, "ranges": {"env_K": [1.0, 20.0]}}}
    with run_limit(100_000):
        spec = CampaignSpec.from_dict(big)
    rss0 = psutil.Process().memory_info().rss
    tasks = tasks_of(spec, tmp_path)
    assert spec.count() == 100_000 and next(tasks)["index"] == 0
    assert sum(1 for _ in tasks) == 99_999
    assert psutil.Process().memory_info().rss - rss0 < 100e6          # never a list of 1e5 tasks
    # a ledger of 20,000 rows: exported in campaign order without holding them all
    store = ResultsStore(tmp_path / "o", spec)
    for i in reversed(range(20_000)):
        store.append({"run_id": f"{i:016x}", "index": i, "repeat": 0, "status": "ok", "failure": "", "error": "",
                      "p.env_K": float(i), "iae": 1.0 / (i + 1), "series_bytes": 0})
    store.close()
    t0 = time.monotonic()
    files = ResultsStore(tmp_path / "o").export()
    assert time.monotonic() - t0 < 30 and files["counts"] == {"ok": 20_000}
    import pyarrow.parquet as pq

    idx = pq.read_table(files["parquet"], columns=["index"]).column("index").to_pylist()
    assert idx == list(range(20_000))


def _dask_cluster_elsewhere(cwd: Path, port: int) -> list[subprocess.Popen]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    common = ["--no-dashboard", "--dashboard-address", "127.0.0.1:0"]
    quiet = {"cwd": cwd, "env": env, "stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL,
             "start_new_session": True}
    return [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1", "--port",
                              str(port), *common], **quiet),
            subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", f"tcp://127.0.0.1:{port}",
                              "--nworkers", "2", "--nthreads", "1", "--host", "127.0.0.1", *common, "--preload",
                              "campaigns.dask_preload"], **quiet)]


def test_dask_workers_that_cannot_see_the_clients_out_lose_nothing(tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    import socket

    from distributed import Client

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = int(s.getsockname()[1])
    elsewhere = tmp_path / "workers"
    elsewhere.mkdir()
    client_dir = tmp_path / "client"
    client_dir.mkdir()
    procs = _dask_cluster_elsewhere(elsewhere, port)
    address = f"tcp://127.0.0.1:{port}"
    try:
        with Client(address, timeout=30) as c:
            c.wait_for_workers(2, timeout=60)
            assert set(c.run(os.getcwd).values()) == {str(elsewhere)}
        monkeypatch.chdir(client_dir)
        spec = CampaignSpec.from_dict({"campaign": {"name": "remote", "repeats": 2}, "base": dict(BASE, duration=1.5),
                                       "grid": {"offset": [round(i * 1e-3, 4) for i in range(8)]}})
        killed: list[int] = []

        def kill_a_worker() -> None:             # mid-campaign: SIGKILL one worker process (not its nanny)
            out = client_dir / "out"
            while not (out / "rows.jsonl").exists() or len((out / "rows.jsonl").read_bytes().splitlines()) < 3:
                time.sleep(0.05)
            kids = [p for p in psutil.Process(procs[1].pid).children() if "resource_tracker" not in " ".join(p.cmdline())]
            killed.append(kids[0].pid)
            os.kill(kids[0].pid, signal.SIGKILL)

        t = threading.Thread(target=kill_a_worker, daemon=True)
        t.start()
        res = run_campaign(spec, "out", scheduler=address)          # a relative path: only the client sees it
        t.join(5)
        assert killed and len(res.rows) == 16 and all(r["status"] == "ok" for r in res.rows)
        store = ResultsStore(client_dir / "out")
        assert all(store.load_series(r["run_id"]).time.size == 751 for r in res.rows)
        assert not (elsewhere / "out").exists()
        lines = store.lines()
        assert len(lines) == len({r["run_id"] for r in lines}) == 16
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=30)


def test_default_timeout_grows_with_the_simulated_duration():
    from campaigns.spec import default_timeout

    spec = CampaignSpec.from_dict({"campaign": {"name": "t"}, "base": BASE})
    assert spec.run_timeout({"duration": 10.0}) == default_timeout(10.0) == 160.0
    spec.timeout_s = 5.0
    assert spec.run_timeout({"duration": 10.0}) == 5.0
    assert math.isclose(default_timeout(0.2), 62.0)
