"""Issue 14, campaigns: processes that die with their parent, per-run timeouts of a hung FMU, failure
kinds and resume, the results-folder lock, the size / hook checks, repair, one-line CLI errors,
atomic report files, per-panel map colours, no faulthandler dumps, the documented loopback cluster."""

from __future__ import annotations

import json
import os
import re
import shlex
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import psutil
import pytest
import tomli_w

from campaigns import CampaignSpec, CampaignSpecError, ResultsStore, run_campaign
from campaigns.errors import ResultsStoreError
from campaigns.executors import InlineExecutor, LocalPoolExecutor
from campaigns.store import comparable
from flexlink.cli import main

ROOT = Path(__file__).resolve().parents[2]
HANG = 0.0321     # tests/campaigns/crash_hook.HANG_OFFSET
BASE = {"robot": "2dof", "controller": "foc", "duration": 0.3, "move_start": 0.05, "move_duration": 0.2,
        "ss_window": 0.1}


def _cli(args: list[str], **kw) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.Popen([sys.executable, "-m", "flexlink.cli", *args], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True, **kw)


def _gone(pid: int) -> bool:
    try:
        return psutil.Process(pid).status() == psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return True


def _wait_children(pid: int, n: int, timeout: float = 30.0) -> list[int]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            kids = [c.pid for c in psutil.Process(pid).children()]
        except psutil.NoSuchProcess:
            kids = []
        if len(kids) >= n:
            return kids
        time.sleep(0.1)
    raise AssertionError(f"process {pid} did not start {n} run processes within {timeout} s")


def _hang_campaign(tmp_path: Path, timeout_s: float = 3.0) -> Path:
    f = tmp_path / "hang.toml"
    f.write_text(tomli_w.dumps({
        "campaign": {"name": "hang", "timeout_s": timeout_s, "system_hook": "tests.campaigns.crash_hook:add_hanger",
                     "repeats": 1},
        "base": BASE, "grid": {"offset": [HANG, 0.0, 0.002, 0.004]}}))
    return f


def test_lock_parent_kill_and_hung_fmu_timeout(crasher_fmu, tmp_path):
    spec = _hang_campaign(tmp_path)
    out = tmp_path / "out"
    first = _cli(["campaign", "run", str(spec), "--out", str(out), "--workers", "2"])
    try:
        runners = _wait_children(first.pid, 2)
        time.sleep(1.0)                                          # the hung run is inside doStep by now
        second = _cli(["campaign", "run", str(spec), "--out", str(out), "--workers", "2"])
        _, err = second.communicate(timeout=60)
        assert second.returncode == 1 and f"PID {first.pid}" in err and "in use by another campaign" in err, err
        assert "Traceback" not in err and len(err.strip().splitlines()) == 1
        os.kill(first.pid, signal.SIGKILL)                       # only the parent
        deadline = time.monotonic() + 5.0
        while not all(_gone(p) for p in runners) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert all(_gone(p) for p in runners), "run processes outlived their parent by more than 5 s"
        left = [f for p in runners for f in Path(tempfile.gettempdir()).glob(f"flexlink-cosim-{p}-*")]
        assert left, "the killed run processes left no FMU extraction folder (nothing to clean up?)"
    finally:
        if first.poll() is None:
            os.killpg(first.pid, signal.SIGKILL)
        first.wait(timeout=30)
    t0 = time.monotonic()
    third = _cli(["campaign", "run", str(spec), "--out", str(out), "--workers", "2"])   # takes the stale lock over
    _, err = third.communicate(timeout=120)
    assert third.returncode == 3, err                           # a run timed out
    rows = {r["p.offset"]: r for r in ResultsStore(out).rows()}
    hung = rows[HANG]
    assert hung["status"] == "timeout" and hung["failure"] == "timeout", hung
    assert "time limit of 3 s" in hung["error"] and "killed" in hung["error"]
    assert all(rows[o]["status"] == "ok" for o in (0.0, 0.002, 0.004))
    assert time.monotonic() - t0 < 60
    assert not [f for f in left if f.exists()], "stale extraction folders of dead run processes were not removed"


@pytest.mark.parametrize("sig", [signal.SIGTERM])
def test_run_processes_die_with_a_terminated_parent(crasher_fmu, tmp_path, sig):
    proc = _cli(["campaign", "run", str(_hang_campaign(tmp_path, 60.0)), "--out", str(tmp_path / "o"),
                 "--workers", "2"])
    try:
        runners = _wait_children(proc.pid, 2)
        time.sleep(0.5)
        os.kill(proc.pid, sig)
        deadline = time.monotonic() + 5.0
        while not all(_gone(p) for p in runners) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert all(_gone(p) for p in runners)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)


def test_a_slow_run_is_stopped_between_steps_with_its_partial_series(tmp_path):
    spec = CampaignSpec.from_dict({"campaign": {"name": "slow", "timeout_s": 0.05, "record": "all"},
                                   "base": dict(BASE, duration=20.0), "grid": {"offset": [0.0]}})
    res = run_campaign(spec, tmp_path, executor=LocalPoolExecutor(1))
    row = res.rows[0]
    assert row["status"] == "timeout" and row["failure"] == "timeout" and "RunTimeout" in row["error"]
    series = ResultsStore(tmp_path).load_series(row["run_id"])
    assert not series.complete and 0 < len(series.time) < 10001


def test_hung_fmu_on_dask_is_recorded_timeout(crasher_fmu, dask_cluster, tmp_path):
    spec = CampaignSpec.from_dict({"campaign": {"name": "hang-dask", "timeout_s": 2.0,
                                                "system_hook": "tests.campaigns.crash_hook:add_hanger"},
                                   "base": BASE, "grid": {"offset": [HANG, 0.0]}})
    t0 = time.monotonic()
    res = run_campaign(spec, tmp_path, scheduler=dask_cluster)
    rows = {r["p.offset"]: r for r in res.rows}
    assert rows[HANG]["status"] == "timeout" and rows[0.0]["status"] == "ok"
    assert time.monotonic() - t0 < 40


def test_dask_worker_and_its_run_process_die_with_the_nanny(crasher_fmu, dask_cluster):
    from distributed import Client

    from campaigns.executors import run_in_runner

    env = dict(os.environ, PYTHONPATH=str(ROOT))
    nanny = subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", dask_cluster, "--nworkers", "1",
                              "--nthreads", "1", "--no-dashboard", "--dashboard-address", "127.0.0.1:0", "--host",
                              "127.0.0.1", "--name", "doomed", "--preload", "campaigns.dask_preload"],
                             cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                             start_new_session=True)
    try:
        with Client(dask_cluster, timeout=10) as c:
            c.wait_for_workers(3, timeout=60)
            addr = next(a for a, w in c.scheduler_info()["workers"].items() if w.get("name") == "doomed")
            spec = CampaignSpec.from_dict({"campaign": {"name": "n", "system_hook": "tests.campaigns.crash_hook:add_hanger"},
                                           "base": BASE, "grid": {"offset": [HANG]}})
            from campaigns.runner import tasks_of

            task = next(tasks_of(spec, "unused-out"))
            fut = c.submit(run_in_runner, task, 0, workers=[addr], pure=False)
            deadline = time.monotonic() + 60
            tree: list[int] = []
            while time.monotonic() < deadline and len(tree) < 2:   # the worker process and its run process
                tree = [p.pid for p in psutil.Process(nanny.pid).children(recursive=True)
                        if "resource_tracker" not in " ".join(p.cmdline())]
                time.sleep(0.2)
            assert len(tree) >= 2, tree
            time.sleep(1.0)
            os.kill(nanny.pid, signal.SIGKILL)
            deadline = time.monotonic() + 5.0
            while not all(_gone(p) for p in tree) and time.monotonic() < deadline:
                time.sleep(0.05)
            assert all(_gone(p) for p in tree), "Dask worker / run process outlived its nanny by more than 5 s"
            fut.cancel()
    finally:
        if nanny.poll() is None:
            os.killpg(nanny.pid, signal.SIGKILL)
        nanny.wait(timeout=30)


def test_infrastructure_failures_are_redone_on_resume_and_retry_failed_redoes_the_rest(crasher_fmu, tmp_path,
                                                                                       monkeypatch):
    spec = CampaignSpec.from_dict({"campaign": {"name": "flaky", "system_hook": "tests.campaigns.crash_hook:flaky"},
                                   "base": BASE, "grid": {"offset": [0.0, 0.002]}})
    monkeypatch.setenv("FLEXLINK_TEST_HOOK_BROKEN", "1")        # the workers cannot import the hook
    res = run_campaign(spec, tmp_path, executor=LocalPoolExecutor(1))
    assert [(r["status"], r["failure"]) for r in res.rows] == [("failed", "infrastructure")] * 2
    monkeypatch.delenv("FLEXLINK_TEST_HOOK_BROKEN")
    again = run_campaign(spec, tmp_path, executor=LocalPoolExecutor(1))
    assert again.skipped == 0 and [r["status"] for r in again.rows] == ["ok", "ok"]     # not "0 of 2 to do"
    store = ResultsStore(tmp_path)
    first = store.rows()[0]
    store.append(dict(first, status="failed", failure="model", error="x"))       # a model failure ...
    store.close()
    assert first["run_id"] in store.finished_ids()                     # ... is kept on resume
    assert first["run_id"] not in store.finished_ids(retry_failed=True)   # ... unless --retry-failed
    res = run_campaign(spec, tmp_path, executor=LocalPoolExecutor(1), retry_failed=True)
    assert res.skipped == 1 and [r["status"] for r in res.rows] == ["ok", "ok"]


def test_size_and_hook_are_checked_before_any_run(tmp_path, caplog):
    big = {"campaign": {"name": "huge"}, "base": BASE,
           "sample": {"method": "random", "n": 10**8, "ranges": {"offset": [0.0, 0.01]}}}
    t0 = time.monotonic()
    with pytest.raises(CampaignSpecError, match=r"100,000,000 runs .*more than the limit of 100,000.*--max-runs"):
        CampaignSpec.from_dict(big)
    assert time.monotonic() - t0 < 2.0
    f = tmp_path / "huge.toml"
    f.write_text(tomli_w.dumps(big))
    assert main(["campaign", "run", str(f), "--out", str(tmp_path / "o"), "--max-runs", "1000"]) == 1
    assert "more than the limit of 1,000" in caplog.text
    hook = {"campaign": {"name": "h", "system_hook": "no_such_module:fn"}, "base": BASE}
    with pytest.raises(CampaignSpecError, match=r"system_hook 'no_such_module:fn' cannot be imported"):
        CampaignSpec.from_dict(hook)
    assert not (tmp_path / "o").exists()


def test_corrupt_middle_line_is_refused_until_repair_then_only_its_run_is_redone(tmp_path, capsys, caplog):
    spec = CampaignSpec.from_dict({"campaign": {"name": "rep"}, "base": BASE, "grid": {"offset": [0.0, 0.002, 0.004]}})
    out = tmp_path / "o"
    reference = [comparable(r) for r in run_campaign(spec, out, executor=InlineExecutor()).rows]
    lines = (out / "rows.jsonl").read_bytes().splitlines(keepends=True)
    lines[1] = lines[1][:20] + b"\x00garbage" + lines[1][40:]          # a corrupt middle line
    (out / "rows.jsonl").write_bytes(b"".join(lines))
    with pytest.raises(ResultsStoreError, match=r"line 2 is corrupt.*flexlink campaign repair"):
        run_campaign(spec, out, executor=InlineExecutor())
    f = tmp_path / "rep.toml"
    f.write_text(tomli_w.dumps(spec.to_dict()))
    assert main(["campaign", "report", str(out)]) == 1 and "campaign repair" in caplog.text
    running = ResultsStore(out, spec, lock=True)                 # a campaign process holds the store
    try:
        with pytest.raises(ResultsStoreError, match=f"in use by another campaign process \\(PID {os.getpid()}"):
            ResultsStore(out).repair()                           # never rewrites the ledger under it
    finally:
        running.close()
    assert main(["campaign", "repair", str(out)]) == 0
    assert "dropped 1 line" in capsys.readouterr().out
    again = run_campaign(spec, out, executor=InlineExecutor())
    assert again.skipped == 2 and [comparable(r) for r in again.rows] == reference


def test_cli_refuses_bad_executor_options_in_one_line(tmp_path, caplog):
    f = tmp_path / "c.toml"
    f.write_text(tomli_w.dumps({"campaign": {"name": "c"}, "base": BASE}))
    for args, text in ((["--scheduler", "garbage"], "'garbage' is not a Dask scheduler address; use tcp://HOST:PORT"),
                       (["--workers", "-3"], "--workers -3: use a positive number"),
                       (["--run-timeout", "0"], "--run-timeout 0.0: use a number of seconds > 0"),
                       (["--reconnect", "-1"], "--reconnect -1.0: use a number of seconds >= 0"),
                       (["--max-runs", "0"], "--max-runs 0: use a positive number of runs")):
        caplog.clear()
        assert main(["campaign", "run", str(f), "--out", str(tmp_path / "o"), *args]) == 1
        errors = [r for r in caplog.records if r.levelname == "ERROR"]
        assert len(errors) == 1 and text in errors[0].getMessage(), caplog.text
    assert not (tmp_path / "o").exists()


def test_crashing_fmu_prints_no_faulthandler_dump(crasher_fmu, tmp_path):
    f = tmp_path / "crash.toml"
    f.write_text(tomli_w.dumps({"campaign": {"name": "crash", "retries": 0,
                                             "system_hook": "tests.campaigns.crash_hook:add_crasher"},
                                "base": BASE, "grid": {"offset": [0.0123, 0.0]}}))
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.run([sys.executable, "-X", "faulthandler", "-m", "flexlink.cli", "campaign", "run", str(f),
                           "--out", str(tmp_path / "o"), "--workers", "1"], cwd=ROOT, env=env, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 3
    assert "Fatal Python error" not in proc.stderr and "Current thread" not in proc.stderr, proc.stderr
    row = next(r for r in ResultsStore(tmp_path / "o").rows() if r["p.offset"] == 0.0123)
    assert row["failure"] == "model" and "crashed its worker process (SIGABRT)" in row["error"]


STALLED_REPORT = """
import functools, io, os, sys, time
import matplotlib
matplotlib.use("Agg")
from matplotlib.backends import backend_agg
original = backend_agg.FigureCanvasAgg.print_png
calls = []
@functools.wraps(original)                   # matplotlib passes only the keywords print_png accepts
def stalled(self, filename_or_obj, *args, **kwargs):
    calls.append(1)
    if len(calls) == 2:                      # the second picture: half written, then the process is killed
        buf = io.BytesIO()
        original(self, buf, *args, **kwargs)
        data = buf.getvalue()
        f = open(filename_or_obj, "wb") if isinstance(filename_or_obj, (str, os.PathLike)) else filename_or_obj
        f.write(data[: len(data) // 2])
        f.flush()
        print("STALLED", flush=True)
        time.sleep(600)
    return original(self, filename_or_obj, *args, **kwargs)
backend_agg.FigureCanvasAgg.print_png = stalled
from flexlink.cli import main
sys.exit(main(["campaign", "report", sys.argv[1]]))
"""


def test_report_files_are_never_truncated_by_a_kill(tmp_path):
    spec = CampaignSpec.from_dict({"campaign": {"name": "rk"}, "base": BASE,
                                   "grid": {"controller": ["foc", "pd65"], "offset": [0.0, 0.01]}})
    out = tmp_path / "o"
    run_campaign(spec, out, executor=InlineExecutor())
    assert main(["campaign", "report", str(out)]) == 0
    before = {p.name: p.read_bytes() for p in (out / "report").glob("*.png")}
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-c", STALLED_REPORT, str(out)], cwd=ROOT, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        assert proc.stdout.readline().strip() == "STALLED"     # killed in the middle of writing a PNG
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    for png in (out / "report").glob("*.png"):
        data = png.read_bytes()
        assert data.endswith(b"IEND\xaeB`\x82") and data == before[png.name], f"{png.name} is truncated"
    assert (out / "report" / "report.html").read_text().endswith("</html>")
    assert main(["campaign", "report", str(out)]) == 0
    assert not list((out / "report").glob(".*.tmp"))          # a killed writer's temp files are removed


def test_map_panels_have_their_own_colour_scale(tmp_path, monkeypatch):
    import campaigns.report as report

    rows = []
    for ctrl, scale in (("foc", 1e-4), ("pd65", 1e-1)):
        for i, off in enumerate((0.0, 0.01)):
            for j, slope in enumerate((0.0, 0.005)):
                rows.append({"run_id": f"{ctrl}{i}{j}", "p.controller": ctrl, "p.offset": off, "p.ramp_slope": slope,
                             "status": "ok", "ss_tip_error_rad": scale * (1 + i + 2 * j)})
    figs = []
    monkeypatch.setattr(report, "_save", lambda fig, path: (figs.append(fig), path)[1])
    report._maps(rows, tmp_path, "ss_tip_error_rad")
    clims = [im.get_clim() for ax in figs[0].axes for im in ax.get_images()]
    assert clims == [(0.0, pytest.approx(4e-4)), (0.0, pytest.approx(0.4))]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_documented_loopback_cluster_listens_on_127_0_0_1_only():
    pytest.importorskip("distributed")
    doc = (ROOT / "docs" / "campaigns.md").read_text()
    block = doc[doc.index("A loopback cluster"):]
    sched = re.search(r"^\s*(dask scheduler [^&\n]*)&", block, re.M).group(1)
    worker = re.search(r"^\s*(dask worker [^\n]*?\\\n[^&\n]*)&", block, re.M).group(1).replace("\\\n", " ")
    port = _free_port()
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    procs = []
    try:
        for cmd in (sched, worker):
            argv = shlex.split(cmd.replace("8786", str(port)))
            module = "distributed.cli.dask_scheduler" if argv[1] == "scheduler" else "distributed.cli.dask_worker"
            procs.append(subprocess.Popen([sys.executable, "-m", module, *argv[2:]], cwd=ROOT, env=env,
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True))
            time.sleep(0.5)
        from distributed import Client

        with Client(f"tcp://127.0.0.1:{port}", timeout=30) as c:
            c.wait_for_workers(2, timeout=60)
        listening = []
        for p in procs:
            for proc in [psutil.Process(p.pid), *psutil.Process(p.pid).children(recursive=True)]:
                listening += [c.laddr for c in proc.net_connections(kind="inet") if c.status == psutil.CONN_LISTEN]
        assert len(listening) >= 5 and all(a.ip == "127.0.0.1" for a in listening), listening
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in procs:
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait(timeout=15)



class _Cluster:
    """A scheduler + one nanny with two single-threaded workers on 127.0.0.1:``port``."""

    def __init__(self, port: int, cwd: Path = ROOT) -> None:
        self.port, self.cwd, self.procs = port, cwd, []
        self.address = f"tcp://127.0.0.1:{port}"

    def start(self) -> "_Cluster":
        env = dict(os.environ, PYTHONPATH=str(ROOT))
        common = ["--no-dashboard", "--dashboard-address", "127.0.0.1:0"]
        quiet = {"cwd": self.cwd, "env": env, "stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL,
                 "start_new_session": True}
        self.procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                                        "--port", str(self.port), *common], **quiet)]
        self.procs.append(subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", self.address,
                                            "--nworkers", "2", "--nthreads", "1", "--host", "127.0.0.1", *common,
                                            "--preload", "campaigns.dask_preload"], **quiet))
        from distributed import Client

        deadline = time.monotonic() + 60
        while True:
            try:
                with Client(self.address, timeout=5) as c:
                    c.wait_for_workers(2, timeout=max(1.0, deadline - time.monotonic()))
                return self
            except (OSError, TimeoutError):
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.3)

    def kill(self) -> None:
        for p in self.procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=30)


def _lines(out: Path) -> list[dict]:
    path = out / "rows.jsonl"
    return [json.loads(x) for x in path.read_text().splitlines()] if path.exists() else []


def _wait_lines(out: Path, n: int, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while len(_lines(out)) < n:
        if time.monotonic() > deadline:
            raise AssertionError(f"fewer than {n} rows after {timeout} s")
        time.sleep(0.1)


def test_dask_client_stops_in_one_line_then_survives_a_scheduler_restart(tmp_path):
    pytest.importorskip("distributed")
    f = tmp_path / "many.toml"
    f.write_text(tomli_w.dumps({"campaign": {"name": "many", "repeats": 2}, "base": dict(BASE, duration=1.5),
                                "grid": {"offset": [round(i * 1e-4, 6) for i in range(24)]}}))
    out = tmp_path / "o"
    cluster = _Cluster(_free_port()).start()
    try:
        # the scheduler goes away for good: one line, exit 1, nothing charged to the runs in flight
        proc = _cli(["campaign", "run", str(f), "--out", str(out), "--scheduler", cluster.address, "--reconnect", "3"])
        _wait_lines(out, 3)
        cluster.kill()
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 1 and "Traceback" not in err, err
        assert "lost the Dask scheduler" in err.strip().splitlines()[-1] and "resume" in err
        assert all(r["status"] == "ok" for r in _lines(out))
        # resumed, and the scheduler is restarted mid-campaign: the client reconnects and finishes
        cluster.start()
        proc = _cli(["campaign", "run", str(f), "--out", str(out), "--scheduler", cluster.address, "--reconnect", "60"])
        _wait_lines(out, len(_lines(out)) + 3)
        cluster.kill()
        cluster.start()
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, err
        lines = _lines(out)
        assert len(lines) == len({r["run_id"] for r in lines}) == 48 and all(r["status"] == "ok" for r in lines)
    finally:
        cluster.kill()


def test_sockets_of_killed_run_processes_are_removed_when_a_run_process_starts(tmp_path):
    from campaigns.run_one import remove_stale_sockets

    binder = ("import os, socket, sys, tempfile, time\n"
              "s = socket.socket(socket.AF_UNIX)\n"
              "s.bind(os.path.join(tempfile.gettempdir(), f'flexlink-campaign-{os.getpid()}-0.sock'))\n"
              "s.listen(1)\nprint('BOUND', flush=True)\ntime.sleep(600)\n")
    proc = subprocess.Popen([sys.executable, "-c", binder], stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout.readline().strip() == "BOUND"
        sock = Path(tempfile.gettempdir()) / f"flexlink-campaign-{proc.pid}-0.sock"
        remove_stale_sockets()
        assert sock.exists()                       # its process is alive: kept
    finally:
        proc.kill()                                # SIGKILL: the process cannot unlink its socket
        proc.wait(timeout=10)
    assert sock.exists()
    remove_stale_sockets()                         # what every run process does when it starts
    assert not sock.exists()
