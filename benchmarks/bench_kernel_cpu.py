"""One student's CPU without a hub: lecture 12's loop in a kernel behind a Jupyter server, per thread.

Run: ``python benchmarks/bench_kernel_cpu.py [--seconds 10] [--rounds 3] [--tree DIR ...] [--variants view,noview]``

The same code a simulated student runs in ``benchmarks/bench_hub_load.py``
(its ``SETUP`` and ``LOOP``: ``QPController`` at the firmware's 84 Hz, the
simulated arm stepped once per cycle, ``viewer.show`` every step over the
widget channel), in a kernel started by a plain ``jupyter server`` on
loopback (no hub, proxy or sandbox), read over the kernel's WebSocket by one
thread that decodes every viewer message, as a browser would. For each run it
reports the CPU seconds of the kernel process and of the Jupyter server
process over the loop (``/proc``, through psutil), per control step and as
cores at the loop's rate, the kernel's busiest threads by name, and the
viewer messages received per second.

Variants, run interleaved (round-robin, ``--rounds`` times each) so that a
busy machine affects them alike; the medians are compared with the first:

* ``view``: the loop with ``viewer.show`` every step (the benchmark's loop);
* ``noview``: the same loop without ``viewer.show`` (the loop's own cost);
* ``fpsN`` (e.g. ``fps15``): ``view`` with the viewer's ``max_fps`` at N instead of 30 (the frames' share);
* ``plain``: ``noview``'s loop in a plain Python process (no kernel), for scale;
* ``unpaced``: ``plain`` without the sleep, the steps back to back (the goal switching every 168 steps, as
  it does at 84 Hz): its CPU per step against ``plain``'s is what pacing alone costs. Paced, every step
  starts with cold caches and branch predictors (the core ran other work for 12 ms), and costs several
  times more than the same step run right after the previous one; no kernel is involved.

``--tree DIR`` (repeatable) runs every variant against the ``umirobot_edu``
package found in ``DIR`` (one Jupyter server per tree, its kernels started
with ``PYTHONPATH=DIR``), e.g. the commit before a change
(``git archive HEAD umirobot_edu | tar -x -C /tmp/before``) beside the working
tree, for before/after figures. ``--protocol v1`` reads the WebSocket with
JupyterLab 4's binary protocol (``v1.kernel.websocket.jupyter.org``) instead of
the legacy JSON one ``bench_hub_load`` uses; the server does less per message
then.

CPU time, not wall-clock rates: the figures are what the processes used, so
they move much less with the load from other work on the machine than a rate
would, but a cold cache costs CPU time too (the loop's steps cost several
times more paced at 84 Hz than run back to back), so compare variants of one
run, not figures of runs on different days.
"""
from __future__ import annotations

import argparse
import json
import os
import secrets
import shutil
import socket
import statistics
import struct
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

import psutil
import requests
import websocket

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_hub_load import LOOP, SETUP, decode_viewer_message  # noqa: E402  the hub benchmark's own cells

ROOT = Path(__file__).resolve().parents[1]
USER = "u01"
V1 = "v1.kernel.websocket.jupyter.org"
#: the kernel's threads by native id, so the per-thread CPU can be named
THREAD_NAMES = "import json, threading; print(json.dumps({t.native_id: t.name for t in threading.enumerate()}))"


def prep(variant: str) -> str:
    """The code run in the kernel before a variant's loop (the viewer's frame period)."""
    if variant == "noview":
        return "pass"
    fps = 30.0 if variant == "view" else float(variant[3:])
    return f"viewer._pacer.period_s = 1 / {fps!r}"


def known(variant: str) -> bool:
    if variant in ("view", "noview", "plain", "unpaced"):
        return True
    try:
        return variant.startswith("fps") and 0 < float(variant[3:]) <= 1000
    except ValueError:
        return False


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """``jupyter server`` on loopback, at the base URL a hub gives a user, its kernels importing ``tree``'s package."""

    def __init__(self, tree: Path, scratch: Path):
        self.port, self.token, self.tree = free_port(), secrets.token_hex(16), tree
        root = scratch / f"root-{self.port}"
        root.mkdir()
        env = dict(os.environ, PYTHONPATH=str(tree), UMIROBOT_VIEWER_MODE="widget",
                   JUPYTER_RUNTIME_DIR=str(scratch / f"runtime-{self.port}"), MPLBACKEND="agg")
        self.log = open(scratch / f"server-{self.port}.log", "w")
        self.process = subprocess.Popen(
            [sys.executable, "-m", "jupyter", "server", "--no-browser", f"--port={self.port}", "--ip=127.0.0.1",
             f"--ServerApp.base_url=/user/{USER}/", f"--IdentityProvider.token={self.token}",
             f"--ServerApp.root_dir={root}"] + (["--allow-root"] if os.geteuid() == 0 else []),
            cwd=root, env=env, stdout=self.log, stderr=subprocess.STDOUT)
        self.url = f"http://127.0.0.1:{self.port}"
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            try:
                if requests.get(f"{self.url}/user/{USER}/api/status", headers=self.headers, timeout=2).ok:
                    return
            except requests.RequestException:
                pass
            if self.process.poll() is not None:
                break
            time.sleep(0.3)
        self.stop()
        raise RuntimeError(f"jupyter server did not start; see {self.log.name}")

    @property
    def headers(self) -> dict:
        return {"Authorization": f"token {self.token}"}

    def stop(self) -> None:
        self.process.terminate()
        try:
            self.process.wait(20)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait(10)
        self.log.close()


class Session:
    """A kernel of ``server`` driven over its WebSocket, read all the time by one thread (the browser)."""

    def __init__(self, server: Server, protocol: str = "legacy"):
        self.server, self.v1 = server, protocol == "v1"
        reply = requests.post(f"{server.url}/user/{USER}/api/kernels", json={"name": "python3"},
                              headers=server.headers, timeout=60)
        reply.raise_for_status()
        self.kernel_id = reply.json()["id"]
        self._ws = websocket.create_connection(
            f"ws://127.0.0.1:{server.port}/user/{USER}/api/kernels/{self.kernel_id}/channels",
            header=[f"Authorization: token {server.token}"], subprotocols=[V1] if self.v1 else None, timeout=60)
        self._ws.settimeout(1.0)
        self.messages = self.frames = self.decode_errors = 0
        self._pending: dict[str, dict] = {}
        self._lock = threading.Lock()
        self._closed = False
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        while not self._closed:
            try:
                data = self._ws.recv()
            except websocket.WebSocketTimeoutException:
                continue
            except (websocket.WebSocketException, OSError):
                return
            if not data:
                return
            if self.v1:
                channel, parts = _v1_parts(data)
                if channel != "iopub":
                    continue
                msg = {"header": json.loads(parts[0]), "parent_header": json.loads(parts[1]),
                       "content": json.loads(parts[3])}
                if msg["header"]["msg_type"] == "comm_msg" and len(parts) > 4:
                    self._viewer_message(msg["content"], parts[4:])
                    continue
            elif isinstance(data, bytes):
                self.messages += 1
                try:
                    self.frames += decode_viewer_message(data)
                except Exception:  # noqa: BLE001 - counted: a front end that cannot read a message
                    self.decode_errors += 1
                continue
            else:
                msg = json.loads(data)
            self._record(msg)

    def _viewer_message(self, content: dict, buffers: list[bytes]) -> None:
        self.messages += 1
        try:
            if content.get("data", {}).get("content", {}).get("type") == "frame":
                from umirobot_edu.viz.frames import decode

                decode(buffers[0])
                self.frames += 1
        except Exception:  # noqa: BLE001
            self.decode_errors += 1

    def _record(self, msg: dict) -> None:
        with self._lock:
            job = self._pending.get(msg.get("parent_header", {}).get("msg_id"))
        if job is None:
            return
        kind = msg["header"]["msg_type"]
        if kind == "stream":
            job["out"].append(msg["content"]["text"])
        elif kind == "error":
            job["error"] = "\n".join(msg["content"]["traceback"])
        elif kind == "status" and msg["content"]["execution_state"] == "idle":
            job["done"].set()

    def execute(self, code: str, timeout_s: float = 300) -> str:
        msg_id = uuid.uuid4().hex
        job = {"out": [], "error": None, "done": threading.Event()}
        with self._lock:
            self._pending[msg_id] = job
        msg = {"header": {"msg_id": msg_id, "username": USER, "session": uuid.uuid4().hex,
                          "msg_type": "execute_request", "version": "5.3"},
               "parent_header": {}, "metadata": {},
               "content": {"code": code, "silent": False, "store_history": False, "user_expressions": {},
                           "allow_stdin": False, "stop_on_error": True}}
        if self.v1:
            self._ws.send(_v1_message("shell", [json.dumps(msg[k]).encode() for k in
                                                ("header", "parent_header", "metadata", "content")]),
                          opcode=websocket.ABNF.OPCODE_BINARY)
        else:
            self._ws.send(json.dumps(dict(msg, channel="shell", buffers=[])))
        if not job["done"].wait(timeout_s):
            raise RuntimeError(f"code did not finish within {timeout_s:.0f} s")
        if job["error"]:
            raise RuntimeError(f"the kernel raised:\n{job['error']}")
        return "".join(job["out"])

    def close(self) -> None:
        self._closed = True
        try:
            self._ws.close()
        except OSError:
            pass
        requests.delete(f"{self.server.url}/user/{USER}/api/kernels/{self.kernel_id}", headers=self.server.headers,
                        timeout=30)


def _v1_parts(data: bytes) -> tuple[str, list[bytes]]:
    (n,) = struct.unpack_from("<Q", data, 0)
    offsets = list(struct.unpack_from(f"<{n}Q", data, 8))
    return data[offsets[0]:offsets[1]].decode(), [data[offsets[i]:offsets[i + 1]] for i in range(1, n - 1)]


def _v1_message(channel: str, parts: list[bytes]) -> bytes:
    raw = channel.encode()
    offsets = [8 * (1 + 1 + len(parts) + 1)]
    offsets.append(offsets[-1] + len(raw))
    for p in parts:
        offsets.append(offsets[-1] + len(p))
    return struct.pack(f"<Q{len(offsets)}Q", len(offsets), *offsets) + raw + b"".join(parts)


def _cpu_s(proc: psutil.Process) -> float:
    t = proc.cpu_times()
    return t.user + t.system


def _threads(proc: psutil.Process) -> dict[int, float]:
    return {t.id: t.user_time + t.system_time for t in proc.threads()}


def run_in_kernel(session: Session, kernel: psutil.Process, server: psutil.Process, variant: str,
                  seconds: float) -> dict:
    session.execute(prep(variant))
    loop = LOOP.format(seconds=float(seconds), view=variant != "noview")
    m0, f0 = session.messages, session.frames
    k0, s0, t0 = _cpu_s(kernel), _cpu_s(server), _threads(kernel)
    out = json.loads(session.execute(loop, seconds + 120).strip().splitlines()[-1])
    k1, s1, t1 = _cpu_s(kernel), _cpu_s(server), _threads(kernel)
    names = {int(k): v for k, v in json.loads(session.execute(THREAD_NAMES).strip().splitlines()[-1]).items()}
    el, steps = out["elapsed_s"], out["steps"]
    per_thread = {names.get(tid, f"native {tid}"): (t1[tid] - t0.get(tid, 0.0)) / el for tid in t1}
    return {"steps": steps, "steps_per_s": steps / el, "kernel_cores": (k1 - k0) / el,
            "server_cores": (s1 - s0) / el, "kernel_ms_per_step": 1e3 * (k1 - k0) / steps,
            "server_ms_per_step": 1e3 * (s1 - s0) / steps, "messages_per_s": (session.messages - m0) / el,
            "frames_per_s": (session.frames - f0) / el, "step_ms_median": out["step_ms_median"],
            "threads": {k: v for k, v in sorted(per_thread.items(), key=lambda kv: -kv[1]) if v > 0.0005}}


PLAIN = """\
import json, os, sys, time
from IPython.display import display
exec(compile({setup!r}.split("viewer = Viewer()")[0] + {setup!r}.split("display(viewer)")[1].rsplit("print(", 1)[0],
             "setup", "exec"))
cpu0 = time.process_time()
exec(compile({loop!r}.split("work_s.sort()")[0], "loop", "exec"))
print(json.dumps({{"steps": steps, "elapsed_s": elapsed, "kernel_cpu_s": cpu}}))
"""


def run_plain(tree: Path, seconds: float, scratch: Path, paced: bool = True) -> dict:
    """The loop without a view in a plain Python process (no kernel, no server); ``paced=False``: back to back."""
    loop = LOOP.format(seconds=float(seconds), view=False)
    if not paced:
        for old, new in (("goals[int((w0 - t0) // 2.0) % 2]", "goals[(steps // 168) % 2]"),
                         ("time.sleep(max(0.0, next_t - time.perf_counter()))", "pass")):
            if old not in loop:
                raise RuntimeError(f"bench_hub_load's LOOP changed: no {old!r} in it")
            loop = loop.replace(old, new)
    code = PLAIN.format(setup=SETUP, loop=loop)
    env = dict(os.environ, PYTHONPATH=str(tree), MPLBACKEND="agg")
    done = subprocess.run([sys.executable, "-c", code], env=env, cwd=scratch, capture_output=True, text=True,
                          timeout=seconds + 120)
    if done.returncode:
        raise RuntimeError(f"the plain loop failed:\n{done.stderr[-2000:]}")
    out = json.loads(done.stdout.strip().splitlines()[-1])
    el, steps = out["elapsed_s"], out["steps"]
    return {"steps": steps, "steps_per_s": steps / el, "kernel_cores": out["kernel_cpu_s"] / el, "server_cores": 0.0,
            "kernel_ms_per_step": 1e3 * out["kernel_cpu_s"] / steps, "server_ms_per_step": 0.0,
            "messages_per_s": 0.0, "frames_per_s": 0.0, "step_ms_median": float("nan"), "threads": {}}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="each loop's length")
    parser.add_argument("--rounds", type=int, default=3, help="runs of every variant, interleaved")
    parser.add_argument("--tree", type=Path, action="append", default=None,
                        help="a folder holding the umirobot_edu package to run (repeatable; default this checkout)")
    parser.add_argument("--variants", default="view,noview,fps15,plain,unpaced",
                        help="comma-separated, from view, noview, fpsN (N frames a second at most), plain, unpaced")
    parser.add_argument("--protocol", default="legacy",
                        help="the WebSocket protocol of the simulated browser: legacy (as bench_hub_load), v1 "
                             "(JupyterLab 4's), or both, comma-separated (a kernel for each, interleaved)")
    parser.add_argument("--json", type=Path, default=None, help="write every run here")
    args = parser.parse_args(argv)
    variants = [v for v in args.variants.split(",") if v]
    unknown = [v for v in variants if not known(v)]
    if unknown:
        parser.error(f"unknown variants {unknown}")
    protocols = [p for p in args.protocol.split(",") if p]
    if not protocols or set(protocols) - {"legacy", "v1"}:
        parser.error(f"--protocol: legacy, v1 or both, got {args.protocol!r}")
    trees = [t.resolve() for t in (args.tree or [ROOT])]
    scratch = Path(tempfile.mkdtemp(prefix="umirobot-kernel-cpu-"))
    servers, sessions = [], []
    runs: dict[tuple[str, str, str], list[dict]] = {}
    try:
        kernels = []
        for tree in trees:
            server = Server(tree, scratch)
            servers.append(server)
            for protocol in protocols:
                session = Session(server, protocol)
                sessions.append(session)
                setup = json.loads(session.execute(SETUP).strip().splitlines()[-1])
                if setup["mode"] != "widget":
                    raise RuntimeError(f"the viewer is not on the widget channel: {setup}")
                kernels.append((tree, protocol, session, psutil.Process(setup["pid"]),
                                psutil.Process(server.process.pid)))
        print(f"{len(kernels)} kernel(s) up; {args.rounds} rounds of {variants}, {args.seconds:.0f} s each, "
              f"protocols {protocols}, load average {os.getloadavg()[0]:.1f}", flush=True)
        for r in range(args.rounds):
            for tree, protocol, session, kernel, server in kernels:
                for variant in variants:
                    if variant in ("plain", "unpaced"):
                        if protocol != protocols[0]:
                            continue  # no WebSocket: once per tree
                        run = run_plain(tree, args.seconds if variant == "plain" else min(args.seconds, 3.0),
                                        scratch, paced=variant == "plain")
                    else:
                        run = run_in_kernel(session, kernel, server, variant, args.seconds)
                    run["load_1min"] = os.getloadavg()[0]
                    runs.setdefault((str(tree), protocol, variant), []).append(run)
                    top = ", ".join(f"{k} {v:.3f}" for k, v in list(run["threads"].items())[:4])
                    print(f"round {r + 1} {tree.name:>10s} {protocol:6s} {variant:7s} kernel "
                          f"{run['kernel_cores']:.3f} + server {run['server_cores']:.3f} cores "
                          f"({run['kernel_ms_per_step']:.2f} + {run['server_ms_per_step']:.2f} ms/step), "
                          f"{run['steps_per_s']:.0f} steps/s, {run['messages_per_s']:.1f} msgs/s, "
                          f"{run['frames_per_s']:.1f} frames/s; threads: {top}",
                          flush=True)
    finally:
        for session in sessions:
            try:
                session.close()
            except Exception:  # noqa: BLE001 - the server goes next anyway
                pass
        for server in servers:
            server.stop()
        shutil.rmtree(scratch, ignore_errors=True)
    print(f"\nmedians over {args.rounds} rounds (cores at the loop's rate; ms/step: kernel + server CPU per step; "
          "ratio: kernel + server against the first row)")
    print(f"{'tree':>12s} {'ws':6s} {'variant':8s} {'kernel':>7s} {'server':>7s} {'total':>7s} {'ms/step':>8s} "
          f"{'msgs/s':>7s} {'ratio':>6s}")
    first = None
    for (tree, protocol, variant), rs in runs.items():
        med = {k: statistics.median(r[k] for r in rs) for k in ("kernel_cores", "server_cores", "kernel_ms_per_step",
                                                                 "server_ms_per_step", "messages_per_s")}
        total = med["kernel_cores"] + med["server_cores"]
        first = first or total
        ws = "-" if variant in ("plain", "unpaced") else protocol
        print(f"{Path(tree).name:>12s} {ws:6s} {variant:8s} {med['kernel_cores']:7.3f} {med['server_cores']:7.3f} "
              f"{total:7.3f} {med['kernel_ms_per_step'] + med['server_ms_per_step']:8.2f} {med['messages_per_s']:7.1f} "
              f"{total / first:6.2f}")
    if args.json:
        args.json.write_text(json.dumps([{"tree": t, "protocol": p, "variant": v, "runs": rs}
                                         for (t, p, v), rs in runs.items()], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
