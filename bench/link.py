"""Benchmark of the hil links: lock-step controller process vs in process, IPC choice, real time.

Prints:

(a) lock-step: wall time per step and real-time factor of the same scenario with the control law
    in the master's process (`cosim.port.LawPort`) and in its own process behind the lock-step link
    (`hil.lockstep.LockstepPort`) on its shared-memory data path and on its socket-only data path,
    and their ratios (targets: >= 30x real time, <= 1.2x the in-process time per step, shared
    memory); best of ``--repeat`` runs with the spread [min-max], then the median of one exchange
    (law included) in each, which the host's load disturbs far less than the means;
(a') the IPC choice: round trip of one step's message (4 doubles out, 2 back) between two Python
    processes over a Unix domain socket, over shared memory with an unbounded spinning waiter, over
    shared memory with a blocking semaphore pair, over the link's own channel (`hil.shm_channel`:
    shared memory, bounded spin, socket doorbell) with the default spin and with spin 0 (every wait
    blocks and is woken by the doorbell), and one `LockstepPort.exchange` with an empty law;
(b) real time over python-can-remote (127.0.0.1): a virtual rig and a controller as real processes,
    at 500 Hz (2-DOF robot, foc) and 1 kHz (1-DOF robot, dalpha): deadline-miss rate and p50/p99/max
    command latency (SYNC sent -> command received at the rig). Targets at 500 Hz: misses <= 1 %,
    p99 <= 1 ms. Run once with normal scheduling and once with the processes and the bus server
    under SCHED_RR (``--rt-priority``, when the host allows it).

Run: ``python bench/link.py [--duration S] [--rt-duration S] [--repeat N] [--skip-realtime]
[--rt-priority N] [--pin no|yes|both]`` (``--pin``: (a) and (a') with the master and the
controller pinned to one CPU each, as ``taskset -c`` does).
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

import numpy as np


ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from controller.registry import make_law  # noqa: E402
from cosim.builtin import builtin_system  # noqa: E402
from cosim.master import Master  # noqa: E402
from cosim.port import LawPort  # noqa: E402
from hil.bus import RemoteBusServer  # noqa: E402
from hil import shm_channel  # noqa: E402
from hil.lockstep import LockstepPort, child_env  # noqa: E402
from hil.pacing import latency_stats  # noqa: E402

N_PING = 20000


# -- (a) lock-step ---------------------------------------------------------------------------------
class _Pinned:
    """Pin this process (and a controller process) to one CPU each, as ``taskset -c`` would."""

    def __init__(self, cpus: tuple[int, int] | None) -> None:
        self.cpus = cpus
        self.saved = os.sched_getaffinity(0)

    def __enter__(self) -> "_Pinned":
        if self.cpus is not None:
            os.sched_setaffinity(0, {self.cpus[0]})
        return self

    def controller(self, pid: int) -> None:
        if self.cpus is not None:
            os.sched_setaffinity(pid, {self.cpus[1]})

    def __exit__(self, *exc: object) -> None:
        os.sched_setaffinity(0, self.saved)


class _TimedPort:
    """A port wrapper that records the wall time of each exchange (for the per-exchange median)."""

    def __init__(self, port, n: int) -> None:
        self.port = port
        self.measured, self.commands, self.sample_time = port.measured, port.commands, port.sample_time
        self.lat = np.zeros(n)
        self.k = 0

    def reset(self) -> None:
        self.port.reset()
        self.k = 0

    def exchange(self, t, measured, out) -> None:
        t0 = time.perf_counter()
        self.port.exchange(t, measured, out)
        self.lat[self.k] = time.perf_counter() - t0
        self.k += 1

    def close(self) -> None:
        pass

    def p50_us(self) -> float:
        return float(np.median(self.lat[:self.k])) * 1e6

    def stalls(self, over_s: float = 100e-6) -> tuple[int, float]:
        """Exchanges longer than ``over_s`` (preempted: the host's load) and what they add to the
        mean [us per exchange]."""
        lat = self.lat[:self.k]
        slow = lat[lat > over_s]
        return len(slow), float(slow.sum() / max(1, len(lat))) * 1e6


def bench_lockstep(system: str, law: str, duration: float, repeat: int,
                   cpus: tuple[int, int] | None = None) -> dict:
    """us per step of ``repeat`` runs: in process, lock-step on shared memory, lock-step on the
    socket data path; plus the median wall time of one exchange in each (law included)."""
    out: dict = {}
    with Master(builtin_system(system)) as m, _Pinned(cpus) as pin:
        n_ex = int(round(duration / m.settings.step_size)) + 2
        lawport = LawPort(make_law(law))
        out["in_process"] = [m.run(lawport, duration=duration).metadata["us_per_step"] for _ in range(repeat)]
        timed = _TimedPort(lawport, n_ex)
        m.run(timed, duration=duration)
        out["in_process_exchange_p50"] = timed.p50_us()
        for transport in ("shm", "socket"):
            with tempfile.TemporaryDirectory(prefix="flxb", dir="/tmp") as d:
                with LockstepPort(Path(d) / "c.sock", controller=law, transport=transport) as port:
                    pin.controller(port.process.pid)
                    out[transport] = [m.run(port, duration=duration).metadata["us_per_step"] for _ in range(repeat)]
                    timed = _TimedPort(port, n_ex)
                    m.run(timed, duration=duration)
                    out[f"{transport}_exchange_p50"] = timed.p50_us()
                    out[f"{transport}_stalls"] = timed.stalls()
                    out[f"{transport}_stats"] = port.stats
        out["step_size"] = m.settings.step_size
    best = min(out["in_process"])
    for key in ("shm", "socket"):
        out[f"ratio_{key}"] = min(out[key]) / best
        # what the link costs when no preemption hits it: the median exchange's excess
        out[f"ratio_{key}_median"] = (best + out[f"{key}_exchange_p50"] - out["in_process_exchange_p50"]) / best
    return out


def _series(xs: list[float], ts: float) -> str:
    return f"{min(xs):6.1f} us/step [{min(xs):.1f}-{max(xs):.1f}] ({ts * 1e6 / min(xs):5.1f}x RT)"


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


def _doorbell_echo(fd: int, sock: socket.socket, spin: float, cpu: int | None) -> None:
    if cpu is not None:
        os.sched_setaffinity(0, {cpu})
    mm = shm_channel.attach_segment(fd, 4096)
    ep = shm_channel.Endpoint(mm, sock, tx_off=128, rx_off=64, spin=spin, cpu_off=0, cpu_side=1)
    rx = ep.rx
    while True:
        s = ep.wait_new(None, "request")
        rx_payload = rx[2]
        ep.tx[2:3] = bytes([rx_payload])
        ep.publish(s)
        if rx_payload == 9:
            ep.release()
            return


def bench_shm_doorbell(spin: float, cpus: tuple[int, int] | None = None) -> tuple[list[float], dict]:
    """Round trip over `hil.shm_channel` (shared memory, bounded spin, socket doorbell)."""
    fd, mm = shm_channel.create_segment(4096)
    a, b = socket.socketpair()
    p = mp.get_context("fork").Process(target=_doorbell_echo, args=(fd, b, spin, cpus and cpus[1]), daemon=True)
    p.start()
    ep = shm_channel.Endpoint(mm, a, tx_off=64, rx_off=128, spin=spin, cpu_off=0, cpu_side=0)
    lat = []
    s = 0
    with _Pinned(cpus):
        for _ in range(N_PING):
            t = time.perf_counter()
            s = (s + 1) & 0xFF
            ep.publish(s)
            ep.wait_for(s, 5.0, "answer")
            lat.append(time.perf_counter() - t)
    ep.tx[2] = 9
    s = (s + 1) & 0xFF
    ep.publish(s)
    ep.wait_for(s, 5.0, "answer")
    p.join(5)
    stats = ep.stats
    ep.release()
    mm.close()
    os.close(fd)
    a.close()
    b.close()
    return lat, stats


class _EmptyLaw:
    """4 measured values, 2 commands, no computation: the lock-step link's own cost."""

    measured, commands, sample_time, name = ("a", "b", "c", "d"), ("x", "y"), 0.001, "empty"

    def reset(self) -> None:
        pass

    def step(self, t, measured, out) -> None:
        pass


def _serve_empty(path: str, cpu: int | None) -> None:
    if cpu is not None:
        os.sched_setaffinity(0, {cpu})
    from hil.lockstep import serve_lockstep

    serve_lockstep(_EmptyLaw(), path)


def bench_lockstep_empty(transport: str, cpus: tuple[int, int] | None = None) -> list[float]:
    """One `LockstepPort.exchange` with an empty law in its own process (4 doubles out, 2 back)."""
    with tempfile.TemporaryDirectory(prefix="flxb", dir="/tmp") as d:
        path = os.path.join(d, "e.sock")
        p = mp.get_context("fork").Process(target=_serve_empty, args=(path, cpus and cpus[1]), daemon=True)
        p.start()
        measured, out = np.zeros(4), np.zeros(2)
        lat = []
        with LockstepPort(path, transport=transport) as port, _Pinned(cpus):
            port.reset()
            for k in range(N_PING):
                t = time.perf_counter()
                port.exchange(k * 1e-3, measured, out)
                lat.append(time.perf_counter() - t)
        p.join(5)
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
    ap.add_argument("--pin", choices=["no", "yes", "both"], default="no",
                    help="(a), (a'): pin the master and the controller to one CPU each (as taskset -c); "
                         "both: an unpinned and a pinned series")
    args = ap.parse_args()

    cpus = sorted(os.sched_getaffinity(0))
    pinned = (cpus[0], cpus[1]) if len(cpus) >= 2 else None
    series = {"no": [None], "yes": [pinned], "both": [None, pinned]}[args.pin]
    for cpu_pair in series:
        where = "unpinned" if cpu_pair is None else f"pinned: master CPU {cpu_pair[0]}, controller CPU {cpu_pair[1]}"
        print(f"(a) lock-step link: controller in its own process vs in the master's process "
              f"[{where}; best of {args.repeat} [min-max]]")
        for system, law in (("flexlink2dof", "foc"), ("flexlink1dof", "dalpha")):
            r = bench_lockstep(system, law, args.duration, args.repeat, cpu_pair)
            ts = r["step_size"]
            print(f"  {system:13s} {law:7s} in process      {_series(r['in_process'], ts)}")
            for key, label in (("shm", "shared memory"), ("socket", "socket only  ")):
                print(f"  {'':21s} lock-step {label} {_series(r[key], ts)}   ratio {r['ratio_' + key]:.2f}"
                      + ("   [targets >= 30x RT, <= 1.2x]" if key == "shm" else ""))
            ip = r["in_process_exchange_p50"]
            n_slow, us_slow = r["shm_stalls"]
            print(f"  {'':21s} one exchange, law included (median): in process {ip:.2f} us, shared memory "
                  f"{r['shm_exchange_p50']:.2f} us (+{r['shm_exchange_p50'] - ip:.2f}), socket "
                  f"{r['socket_exchange_p50']:.2f} us (+{r['socket_exchange_p50'] - ip:.2f}); ratio "
                  f"in-process best + median link cost: shared memory {r['ratio_shm_median']:.2f}, "
                  f"socket {r['ratio_socket_median']:.2f}")
            print(f"  {'':21s} shared memory, one timed run: {n_slow} exchanges > 100 us (preempted) add "
                  f"{us_slow:.1f} us/step to its mean; all runs: waits blocked {r['shm_stats']['blocked']}, "
                  f"late wake-ups {r['shm_stats']['late']}, CPU yields {r['shm_stats']['yields']}")
        print(f"(a') IPC round trip, one step's message, two Python processes [{where}]")
        print(f"  Unix domain socket                       {_fmt(bench_uds())}")
        print(f"  shared memory, spinning                  {_fmt(bench_shm_spin())}   (unbounded: burns a core)")
        print(f"  shared memory, semaphores                {_fmt(bench_shm_semaphore())}")
        lat, st = bench_shm_doorbell(200e-6, cpu_pair)
        print(f"  shm + socket doorbell, spin 200 us       {_fmt(lat)}   (hil.shm_channel; blocked {st['blocked']})")
        lat, st = bench_shm_doorbell(0.0, cpu_pair)
        print(f"  shm + socket doorbell, spin 0            {_fmt(lat)}   (every wait blocks; late {st['late']})")
        print(f"  LockstepPort, empty law, shared memory   {_fmt(bench_lockstep_empty('shm', cpu_pair))}")
        print(f"  LockstepPort, empty law, socket only     {_fmt(bench_lockstep_empty('socket', cpu_pair))}")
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
