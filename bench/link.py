"""Benchmark of the hil links: lock-step controller process vs in process, IPC choice, real time.

Prints:

(a) lock-step: wall time per step and real-time factor of the same scenario with the control law
    in the master's process (`cosim.port.LawPort`) and in its own process behind the Unix-socket
    lock-step link (`hil.lockstep.LockstepPort`), and their ratio (targets: >= 30x real time,
    <= 1.5x the in-process time per step); best of ``--repeat`` runs;
(a') the IPC choice: round trip of one step's message (4 doubles out, 2 back) between two Python
    processes over a Unix domain socket, over shared memory with a spinning waiter, and over shared
    memory with a blocking semaphore pair;
(b) real time over python-can-remote (127.0.0.1): a virtual rig and a controller as real processes,
    at 500 Hz (2-DOF robot, foc) and 1 kHz (1-DOF robot, dalpha): deadline-miss rate and p50/p99/max
    command latency (SYNC sent -> command received at the rig). Targets at 500 Hz: misses <= 1 %,
    p99 <= 1 ms. Run once with normal scheduling and once with the processes and the bus server
    under SCHED_RR (``--rt-priority``, when the host allows it).

Run: ``python bench/link.py [--duration S] [--rt-duration S] [--repeat N] [--skip-realtime]
[--rt-priority N]``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import socket
import struct
import subprocess
import sys
import tempfile
import time
from multiprocessing import shared_memory
from pathlib import Path


ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from controller.registry import make_law  # noqa: E402
from cosim.builtin import builtin_system  # noqa: E402
from cosim.master import Master  # noqa: E402
from cosim.port import LawPort  # noqa: E402
from hil.bus import RemoteBusServer  # noqa: E402
from hil.lockstep import LockstepPort, child_env  # noqa: E402
from hil.pacing import latency_stats  # noqa: E402

N_PING = 20000


# -- (a) lock-step ---------------------------------------------------------------------------------
def bench_lockstep(system: str, law: str, duration: float, repeat: int) -> dict[str, float]:
    with Master(builtin_system(system)) as m:
        best_in = min(m.run(LawPort(make_law(law)), duration=duration).metadata["us_per_step"]
                      for _ in range(repeat))
        with tempfile.TemporaryDirectory(prefix="flxb", dir="/tmp") as d:
            with LockstepPort(Path(d) / "c.sock", controller=law) as port:
                best_ls = min(m.run(port, duration=duration).metadata["us_per_step"] for _ in range(repeat))
        ts = m.settings.step_size
    return {"in_process_us": best_in, "lockstep_us": best_ls, "ratio": best_ls / best_in,
            "rtf_in_process": ts * 1e6 / best_in, "rtf_lockstep": ts * 1e6 / best_ls}


# -- (a') IPC ------------------------------------------------------------------------------------
def _uds_echo(path: str) -> None:
    srv = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    srv.bind(path)
    srv.listen(1)
    conn, _ = srv.accept()
    buf = bytearray(40)
    view = memoryview(buf)
    out = bytes(17)
    while True:
        got = 0
        while got < 40:
            k = conn.recv_into(view[got:], 40 - got)
            if k == 0:
                return
            got += k
        conn.sendall(out)


def bench_uds() -> list[float]:
    with tempfile.TemporaryDirectory(prefix="flxb", dir="/tmp") as d:
        path = os.path.join(d, "p.sock")
        p = mp.Process(target=_uds_echo, args=(path,), daemon=True)
        p.start()
        while not os.path.exists(path):
            time.sleep(0.01)
        s = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
        s.connect(path)
        req = struct.pack("<Bd4d", 1, 0.0, 1.0, 2.0, 3.0, 4.0)[:40].ljust(40, b"\0")
        rsp = bytearray(17)
        lat = []
        for _ in range(N_PING):
            t = time.perf_counter()
            s.sendall(req)
            s.recv_into(rsp, 17)
            lat.append(time.perf_counter() - t)
        s.close()
        p.join(2)
    return lat


def _shm_echo_spin(name: str) -> None:
    shm = shared_memory.SharedMemory(name=name)
    flag = shm.buf
    while True:
        while flag[0] != 1:
            if flag[0] == 9:
                shm.close()
                return
        flag[1:17] = flag[17:33]
        flag[0] = 2


def bench_shm_spin() -> list[float]:
    shm = shared_memory.SharedMemory(create=True, size=64)
    try:
        p = mp.Process(target=_shm_echo_spin, args=(shm.name,), daemon=True)
        p.start()
        buf = shm.buf
        buf[0] = 0
        lat = []
        for _ in range(N_PING // 4):
            t = time.perf_counter()
            buf[0] = 1
            while buf[0] != 2:
                pass
            lat.append(time.perf_counter() - t)
        buf[0] = 9
        p.join(2)
    finally:
        shm.close()
        shm.unlink()
    return lat


def _sem_echo(req, rsp, n: int) -> None:
    for _ in range(n):
        req.acquire()
        rsp.release()


def bench_shm_semaphore() -> list[float]:
    req, rsp = mp.Semaphore(0), mp.Semaphore(0)
    p = mp.Process(target=_sem_echo, args=(req, rsp, N_PING), daemon=True)
    p.start()
    lat = []
    for _ in range(N_PING):
        t = time.perf_counter()
        req.release()
        rsp.acquire()
        lat.append(time.perf_counter() - t)
    p.join(2)
    return lat


# -- (b) real time over CAN ----------------------------------------------------------------------
def bench_realtime(system: str, law: str, duration: float, rt_priority: int = 0) -> dict:
    fl = [sys.executable, "-m", "flexlink.cli"]
    rt = ["--rt-priority", str(rt_priority)]
    with RemoteBusServer(rt_priority=rt_priority) as srv, tempfile.TemporaryDirectory(prefix="flxb") as d:
        # wide timeouts: this measures the link, a stall must not end the run
        ctrl = subprocess.Popen([*fl, "controller", "--link", "can", "--controller", law,
                                 "--sensor-timeout", "1", *rt, *srv.cli_args()],
                                env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        rig = subprocess.run([*fl, "rig", "--system", system, "--mode", "realtime", "--duration", str(duration),
                              "--command-timeout", "1", "--out", d, *rt, *srv.cli_args()],
                             env=child_env(), capture_output=True, text=True, timeout=duration + 120)
        ctrl.communicate(timeout=30)
        if rig.returncode != 0:
            raise RuntimeError(f"rig failed: {rig.stderr}")
        return json.loads(rig.stdout)


def _fmt(lat: list[float]) -> str:
    s = latency_stats(lat)
    return f"p50 {s['p50_ms'] * 1e3:7.1f} us  p99 {s['p99_ms'] * 1e3:7.1f} us  max {s['max_ms'] * 1e3:8.1f} us"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--duration", type=float, default=5.0, help="lock-step run length [s sim]")
    ap.add_argument("--rt-duration", type=float, default=10.0, help="real-time run length [s]")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--skip-realtime", action="store_true")
    ap.add_argument("--rt-priority", type=int, default=5,
                    help="SCHED_RR priority of the second real-time series (0: skip it)")
    args = ap.parse_args()

    print("(a) lock-step link: controller in its own process vs in the master's process")
    for system, law in (("flexlink2dof", "foc"), ("flexlink1dof", "dalpha")):
        r = bench_lockstep(system, law, args.duration, args.repeat)
        print(f"  {system:13s} {law:7s} in process {r['in_process_us']:7.1f} us/step ({r['rtf_in_process']:6.1f}x RT)"
              f"   lock-step {r['lockstep_us']:7.1f} us/step ({r['rtf_lockstep']:6.1f}x RT)"
              f"   ratio {r['ratio']:.2f}   [targets >= 30x RT, <= 1.5x]")
    print("(a') IPC round trip, one step's message, two Python processes")
    print(f"  Unix domain socket        {_fmt(bench_uds())}")
    print(f"  shared memory, spinning   {_fmt(bench_shm_spin())}   (burns a core per waiting side)")
    print(f"  shared memory, semaphores {_fmt(bench_shm_semaphore())}")
    if args.skip_realtime:
        return
    print(f"(b) real time over python-can-remote (127.0.0.1), {args.rt_duration:g} s each")
    for prio in (0, args.rt_priority) if args.rt_priority else (0,):
        sched = f"SCHED_RR {prio}" if prio else "normal scheduling"
        for label, system, law in (("500 Hz", "flexlink2dof", "foc"), ("1 kHz", "flexlink1dof", "dalpha")):
            r = bench_realtime(system, law, args.rt_duration, prio)
            lat = r["command_latency"]
            print(f"  {label:6s} {system:13s} {law:7s} [{sched}] steps {r['steps']}  deadline misses "
                  f"{r['deadline_misses']} ({100 * r['deadline_miss_rate']:.2f} %)  overruns {r['loop_overruns']}"
                  f"  latency p50 {lat['p50_ms']:.3f} ms  p99 {lat['p99_ms']:.3f} ms  max {lat['max_ms']:.3f} ms"
                  + ("   [targets: misses <= 1 %, p99 <= 1 ms]" if label == "500 Hz" else ""))


if __name__ == "__main__":
    main()
