"""Sizing the course hub: N simulated students, each running lecture 12's control loop with the viewer.

Run: ``python benchmarks/bench_hub_load.py --users 4 [--users 8 ...] --seconds 30 [--cache DIR] [--json OUT]
[--keep-logs DIR]`` (each N's whole hub log, with every server's and kernel's output, kept as ``DIR/hub-N.log``)

For each N it starts the demo hub (:func:`umirobot_edu.instructor.hub.demo.start_demo`,
loopback only) with users ``u01..uNN``, logs in as the demo's admin
(``DEMO_ADMIN``) through the login form and makes an API token, then

1. spawns all N servers at once through the hub's REST API
   (``POST /hub/api/users/NAME/server``, a timeout per spawn) and times each
   from its request to the hub reporting it ready;
2. samples each user's sandbox memory while idle (server up, no kernel);
3. starts a kernel in every server (kernels REST API + its WebSocket, read by
   one thread per user, which is the "browser": it receives every comm
   message the viewer sends), runs lecture 12's imports and set-up there with
   ``Viewer()``, which on a hub is the widget channel (no meshcat server, no
   port), and then, in all kernels at once, lecture 12's control loop
   (``QPController`` at the firmware's 84 Hz with the 1 degree-per-cycle rows,
   the simulated arm stepped once per cycle, ``viewer.show`` every step)
   paced on the wall clock for ``--seconds``, the goal switching every 2 s so
   the arm keeps moving;
4. reports per user: start time, memory idle and during the loop (PSS, the
   resident memory with shared pages split among the processes sharing them,
   when psutil can read it, else RSS; the report says which, and gives RSS
   beside it), control steps
   per second achieved against the 84 Hz asked for, the median and 95th
   percentile of one step's time, CPU used by the whole sandbox (kernel and
   Jupyter server), the viewer's messages per second, and the frames per
   second its simulated front end applied: every viewer message received
   and decoded (a frame's binary buffer, or, for the viewer before frames,
   each batch's msgpack commands), not pixels painted; and the hub's own
   memory and CPU (JupyterHub, configurable-http-proxy and the
   ``umirobot-quiz`` service, each) and the machine's load average.

Refuses an N whose memory would not fit (psutil's available memory over the
measured figure per user, plus the hub's). Ctrl-C or any error stops the hub
and every server (the demo's own :meth:`DemoHub.stop`) and checks that no
process is left.
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import signal
import statistics
import struct
import sys
import tempfile
import threading
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import psutil
import requests
import umsgpack
import websocket

from umirobot_edu.instructor.hub import demo, processes
from umirobot_edu.instructor.hub.environment import copy_source

ROOT = Path(__file__).resolve().parents[1]
#: measured here (docs/deploy.md, "Sizing"): one user's sandbox during the loop, and the hub's three processes;
#: with a margin, to refuse an N that would not fit in memory
PER_USER_MB = 400.0
HUB_MB = 400.0
#: JupyterHub's default concurrent_spawn_limit: more pending spawns at once are refused by the hub itself
MAX_USERS = 100

SETUP = """\
import json, math, os, time
import cvxpy as cp                       # lecture 12's imports: what a student's kernel holds
import matplotlib.pyplot as plt
import numpy as np
import quadprog
from IPython.display import display
from umirobot_edu import UMIRobot, connect
from umirobot_edu.arms.firmware.board import FIRMWARE_RATE_HZ
from umirobot_edu.control import QPController
from umirobot_edu.viz.viewer import Viewer

robot = UMIRobot()
viewer = Viewer()                        # on a hub: the widget channel
display(viewer)
T_arm = 1 / FIRMWARE_RATE_HZ             # lecture 12's last loop: the firmware's rate
ctrl_arm = QPController(robot, sampling_time=T_arm)
speed = math.radians(1.0) / T_arm
ctrl_arm.add_constraint(np.vstack([np.eye(5), -np.eye(5)]), np.full(10, speed))
goals = [robot.fkine(q) for q in ([0.6, 0.3, 0.5, 0.2, 0.4], [-0.6, 0.2, 0.6, -0.3, 0.2])]
print(json.dumps({"mode": viewer.mode, "rate_hz": FIRMWARE_RATE_HZ, "pid": os.getpid()}))
"""
LOOP = """\
steps = late = 0
work_s = []
with connect("sim", realtime=False) as arm:
    q_d = arm.read().q.copy()
    cpu0 = time.process_time()
    t0 = next_t = time.perf_counter()
    while time.perf_counter() - t0 < {seconds!r}:
        w0 = time.perf_counter()
        goal = goals[int((w0 - t0) // 2.0) % 2]
        q_d = q_d + ctrl_arm.step(q_d, goal.translation, goal.rotation) * T_arm
        arm.set_targets(q_d)
        state = arm.stepping.step(1)
        if {view!r}:
            viewer.show(state.q, gripper=state.gripper)
        w1 = time.perf_counter()
        work_s.append(w1 - w0)
        steps += 1
        next_t += T_arm
        if next_t < w1 - T_arm:          # a whole period behind: start again from now, no burst to catch up
            late += 1
            next_t = w1
        time.sleep(max(0.0, next_t - time.perf_counter()))
    elapsed = time.perf_counter() - t0
    cpu = time.process_time() - cpu0
work_s.sort()
viewer.flush() if hasattr(viewer, "flush") else None   # the last pose (a viewer before frames has none pending)
print(json.dumps({{"steps": steps, "elapsed_s": elapsed, "late": late, "kernel_cpu_s": cpu,
                  "step_ms_median": 1e3 * work_s[len(work_s) // 2], "step_ms_p95": 1e3 * work_s[int(0.95 * len(work_s))],
                  "batches_sent": viewer.sink.batches_sent, "frames_sent": getattr(viewer.sink, "frames_sent", 0)}}))
"""


class LoadTestError(RuntimeError):
    """The load test could not run or a user failed; ``str()`` says which and why."""


class KernelSession:
    """A kernel in a user's server, driven over the hub like a browser: REST to start it, its WebSocket to run code.

    One thread reads the WebSocket all the time (as a browser would), so the
    viewer's comm messages are delivered and counted, never left to pile up.
    """

    def __init__(self, url: str, port: int, user: str, token: str, timeout_s: float = 120.0):
        self.user, self.url, self._headers = user, url, {"Authorization": f"token {token}"}
        reply = requests.post(f"{url}/user/{user}/api/kernels", json={"name": "python3"}, headers=self._headers,
                              timeout=timeout_s)
        if reply.status_code != 201:
            raise LoadTestError(f"{user}: starting a kernel gave {reply.status_code}: {reply.text[:300]}")
        self.kernel_id = reply.json()["id"]
        self._ws = websocket.create_connection(
            f"ws://127.0.0.1:{port}/user/{user}/api/kernels/{self.kernel_id}/channels",
            header=[f"Authorization: token {token}"], timeout=timeout_s)
        self._ws.settimeout(1.0)
        self.comm_messages = 0
        self.frames_applied = 0  # viewer messages decoded, as a page would before applying them
        self.decode_errors = 0
        self._lock = threading.Lock()
        self._pending: dict[str, dict] = {}
        self._closed = False
        self._reader = threading.Thread(target=self._read, name=f"ws-{user}", daemon=True)
        self._reader.start()

    def _read(self) -> None:
        while not self._closed:
            try:
                frame = self._ws.recv()
            except websocket.WebSocketTimeoutException:
                continue
            except (websocket.WebSocketException, OSError):
                return
            if not frame:  # the connection closed
                return
            if isinstance(frame, bytes):
                # a message with binary buffers: only the viewer's have them here. Decoded as the page
                # would (not painted): this process stands in for N browsers, which a hub machine does not run
                self.comm_messages += 1
                try:
                    self.frames_applied += decode_viewer_message(frame)
                except Exception:  # noqa: BLE001 - counted: a front end that cannot read a message
                    self.decode_errors += 1
                continue
            msg = json.loads(frame)
            with self._lock:
                job = self._pending.get(msg.get("parent_header", {}).get("msg_id"))
            if job is None:
                continue
            kind = msg["header"]["msg_type"]
            if kind == "stream":
                job["out"].append(msg["content"]["text"])
            elif kind == "error":
                job["error"] = "\n".join(msg["content"]["traceback"])
            elif kind == "status" and msg["content"]["execution_state"] == "idle":
                job["done"].set()

    def execute(self, code: str, timeout_s: float) -> str:
        """Run ``code``; its stdout. Raises :class:`LoadTestError` on an error or after ``timeout_s``."""
        msg_id = uuid.uuid4().hex
        job = {"out": [], "error": None, "done": threading.Event()}
        with self._lock:
            self._pending[msg_id] = job
        self._ws.send(json.dumps({
            "header": {"msg_id": msg_id, "username": self.user, "session": uuid.uuid4().hex,
                       "msg_type": "execute_request", "version": "5.3"},
            "parent_header": {}, "metadata": {}, "channel": "shell", "buffers": [],
            "content": {"code": code, "silent": False, "store_history": False, "user_expressions": {},
                        "allow_stdin": False, "stop_on_error": True}}))
        if not job["done"].wait(timeout_s):
            raise LoadTestError(f"{self.user}: code did not finish within {timeout_s:.0f} s")
        if job["error"]:
            raise LoadTestError(f"{self.user}: the kernel raised:\n{job['error']}")
        return "".join(job["out"])

    def close(self) -> None:
        self._closed = True
        try:
            self._ws.close()
        except OSError:
            pass
        requests.delete(f"{self.url}/user/{self.user}/api/kernels/{self.kernel_id}", headers=self._headers,
                        timeout=30)


def decode_viewer_message(data: bytes) -> int:
    """Decode one viewer message from the kernel's WebSocket as the page would; 1 if it was a frame of the pose.

    Jupyter's binary WebSocket message: a big-endian u32 count n, n u32 offsets, the JSON message, then
    its buffers. A ``frame`` (umirobot_edu/viz/frames.py) is one buffer of node ids and float32
    matrices; a ``batch`` (the viewer before frames sent one per ``show``) is one msgpack command per buffer.
    """
    (n,) = struct.unpack_from("!I", data, 0)
    offsets = list(struct.unpack_from(f"!{n}I", data, 4)) + [len(data)]
    parts = [data[offsets[i]: offsets[i + 1]] for i in range(n)]
    msg = json.loads(parts[0])
    kind = msg.get("content", {}).get("data", {}).get("content", {}).get("type")
    if kind == "frame":
        from umirobot_edu.viz.frames import decode

        decode(parts[1])
        return 1
    if kind == "batch":
        for b in parts[1:]:
            umsgpack.unpackb(b)
        return 1
    return 0


def login(url: str, user: str, password: str, note: str = "load test") -> tuple[requests.Session, str]:
    """Log in as ``user`` through the hub's login form (as a browser does); the session and a new API token."""
    session = requests.Session()
    page = session.get(f"{url}/hub/login", timeout=10)
    xsrf = session.cookies.get("_xsrf") or re.search(r'name="_xsrf" value="([^"]+)"', page.text).group(1)
    reply = session.post(f"{url}/hub/login", data={"username": user, "password": password, "_xsrf": xsrf},
                         allow_redirects=False, timeout=10)
    if reply.status_code != 302:
        raise LoadTestError(f"logging in as {user} gave {reply.status_code}: {reply.text[:500]}")
    # the XSRF token is bound to the new login session: take the one the hub's page now carries
    home = session.get(f"{url}/hub/home", timeout=10)
    xsrf = re.search(r"xsrf_token:\s*['\"]([^'\"]+)", home.text).group(1)
    made = session.post(f"{url}/hub/api/users/{user}/tokens", json={"note": note, "expires_in": 7200},
                        headers={"X-XSRFToken": xsrf}, timeout=10)
    if made.status_code != 201:
        raise LoadTestError(f"making {user}'s token gave {made.status_code}: {made.text[:300]}")
    return session, made.json()["token"]


def memory_metric() -> str:
    """``"pss"`` when psutil reads it for other processes here (Linux, as root or the same user), else ``"rss"``."""
    try:
        return "pss" if hasattr(psutil.Process(os.getpid()).memory_full_info(), "pss") else "rss"
    except (psutil.Error, OSError):
        return "rss"


def _mb(procs: list[psutil.Process], metric: str) -> tuple[float, float]:
    """(``metric``, RSS) of ``procs`` together, in MB."""
    total = rss = 0
    for p in procs:
        try:
            info = p.memory_full_info() if metric == "pss" else p.memory_info()
        except psutil.Error:
            continue
        total += getattr(info, metric)
        rss += info.rss
    return total / 1e6, rss / 1e6


def _cpu_s(procs: list[psutil.Process]) -> float:
    total = 0.0
    for p in procs:
        try:
            t = p.cpu_times()
            total += t.user + t.system
        except psutil.Error:
            continue
    return total


def sandboxes(hub_pid: int) -> dict[str, list[psutil.Process]]:
    """Each user's sandbox: the outer bwrap process (its environment names the user) and all inside it."""
    found = {}
    for p in psutil.Process(hub_pid).children(recursive=True):
        try:
            if p.name() == "bwrap" and p.parent().name() != "bwrap":
                user = p.environ().get("JUPYTERHUB_USER")
                if user:
                    found[user] = [p] + p.children(recursive=True)
        except psutil.Error:
            continue
    return found


def hub_processes(hub_pid: int) -> dict[str, list[psutil.Process]]:
    """The hub's own processes: JupyterHub itself, configurable-http-proxy, the quiz service."""
    found = {"hub": [psutil.Process(hub_pid)], "proxy": [], "service": []}
    for p in psutil.Process(hub_pid).children(recursive=True):
        try:
            cmd = " ".join(p.cmdline())
        except psutil.Error:
            continue
        if "configurable-http-proxy" in cmd:
            found["proxy"].append(p)
        elif "umirobot_edu.instructor.hub.service" in cmd:
            found["service"].append(p)
    return found


class Sampler:
    """Samples every user's memory, the hub's and the load average once a second, keeping the peaks."""

    def __init__(self, hub_pid: int, metric: str, period_s: float = 1.0):
        self.hub_pid, self.metric, self.period_s = hub_pid, metric, period_s
        self.users: dict[str, float] = {}
        self.users_rss: dict[str, float] = {}
        self.hub: dict[str, float] = {}
        self.load_1min: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def sample(self) -> None:
        for user, procs in sandboxes(self.hub_pid).items():
            mb, rss = _mb(procs, self.metric)
            self.users[user] = max(self.users.get(user, 0.0), mb)
            self.users_rss[user] = max(self.users_rss.get(user, 0.0), rss)
        for name, procs in hub_processes(self.hub_pid).items():
            self.hub[name] = max(self.hub.get(name, 0.0), _mb(procs, self.metric)[0])
        self.load_1min.append(os.getloadavg()[0])

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            self.sample()

    def __enter__(self) -> "Sampler":
        self.sample()
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()


def memory_cap(per_user_mb: float = PER_USER_MB, hub_mb: float = HUB_MB) -> int:
    """How many users fit in this machine's available memory now (90% of it, the hub's share first)."""
    available_mb = psutil.virtual_memory().available / 1e6
    return max(0, int((0.9 * available_mb - hub_mb) // per_user_mb))


def _spawn_all(url: str, headers: dict, users: list[str], timeout_s: float) -> dict[str, float]:
    """POST every spawn at once; poll until each is ready; seconds from its request to ready."""
    requested: dict[str, float] = {}

    def post(user: str) -> None:
        requested[user] = time.monotonic()
        reply = requests.post(f"{url}/hub/api/users/{user}/server", headers=headers, timeout=timeout_s)
        if reply.status_code not in (201, 202):
            raise LoadTestError(f"spawning {user} gave {reply.status_code}: {reply.text[:300]}")

    started: dict[str, float] = {}
    with ThreadPoolExecutor(len(users)) as pool:
        posts = [pool.submit(post, u) for u in users]
        deadline = time.monotonic() + timeout_s
        while len(started) < len(users) and time.monotonic() < deadline:
            for future in posts:
                if future.done() and future.exception():
                    raise future.exception()
            for model in requests.get(f"{url}/hub/api/users", headers=headers, timeout=30).json():
                server = model.get("servers", {}).get("")
                if model["name"] in requested and model["name"] not in started and server and server.get("ready"):
                    started[model["name"]] = time.monotonic() - requested[model["name"]]
            time.sleep(0.25)
    missing = sorted(set(users) - set(started))
    if missing:
        raise LoadTestError(f"servers not ready within {timeout_s:.0f} s of their spawn request: {missing}")
    return started


def _in_parallel(func, items: list, timeout_s: float) -> list:
    with ThreadPoolExecutor(len(items)) as pool:
        return [f.result(timeout_s) for f in [pool.submit(func, item) for item in items]]


def run_load_test(users: int, seconds: float = 30.0, cache_dir: Path | None = None, source: Path | None = None,
                  spawn_timeout_s: float = 120.0, per_user_mb: float = PER_USER_MB, log=print,
                  view: bool = True, keep_logs: Path | None = None) -> dict:
    """Start the demo hub with ``users`` users, run the loop in each for ``seconds``; the report (a dict).

    ``source`` is the course folder students get (default: a snapshot of this
    repository, as ``tests/test_hub.py`` builds it); ``cache_dir`` the
    students' environment cache (default ``~/.cache/umirobot-edu/hub``).
    """
    if not 1 <= users <= MAX_USERS:
        raise LoadTestError(f"--users must be 1..{MAX_USERS} (JupyterHub's concurrent spawn limit), got {users}")
    if not 1 <= seconds <= 600:
        raise LoadTestError(f"--seconds must be 1..600 (each user's loop), got {seconds}")
    cap = memory_cap(per_user_mb)
    if users > cap:
        raise LoadTestError(f"{users} users need about {users * per_user_mb + HUB_MB:.0f} MB, but this machine has "
                            f"{psutil.virtual_memory().available / 1e6:.0f} MB available: at most {cap} users here")
    names = [f"u{i:0{max(2, len(str(users)))}d}" for i in range(1, users + 1)]
    scratch = Path(tempfile.mkdtemp(prefix="umirobot-hub-load-"))
    metric = memory_metric()
    report: dict = {"users": users, "seconds": seconds, "view": view, "memory_metric": metric, "cpus": psutil.cpu_count(),
                    "memory_total_gb": psutil.virtual_memory().total / 2**30, "load_avg_start": os.getloadavg(),
                    "other_hubs": _other_hubs(), "scratch_dir": str(scratch)}
    hub = None
    previous = signal.signal(signal.SIGTERM, _interrupt) if threading.current_thread() is threading.main_thread() else None
    try:
        if source is None:  # one snapshot: the working tree may change while we run
            source = copy_source(ROOT, scratch / "course")
        t0 = time.monotonic()
        hub = demo.start_demo(demo.free_port(), tuple(names), source=Path(source), state_dir=scratch / "state",
                              cache_dir=cache_dir, log=log)
        report["hub_start_s"] = time.monotonic() - t0
        log(f"load: hub up in {report['hub_start_s']:.0f} s at {hub.url}; spawning {users} servers at once ...")
        _, token = login(hub.url, demo.DEMO_ADMIN, hub.admin_password)
        headers = {"Authorization": f"token {token}"}
        port = int(hub.url.rsplit(":", 1)[1])
        start_s = _spawn_all(hub.url, headers, names, spawn_timeout_s)
        log("load: servers ready in " + ", ".join(f"{u} {s:.0f} s" for u, s in sorted(start_s.items())))
        time.sleep(3.0)  # let the fresh servers settle before the idle figure
        idle = Sampler(hub.process.pid, metric)
        idle.sample()
        sessions = _in_parallel(lambda u: KernelSession(hub.url, port, u, token), names, 300)
        try:
            setups = _in_parallel(lambda s: json.loads(s.execute(SETUP, 300).strip().splitlines()[-1]), sessions, 310)
            if any(s["mode"] != "widget" for s in setups):
                raise LoadTestError(f"the viewer is not on the widget channel in every kernel: {setups}")
            boxes, own = sandboxes(hub.process.pid), hub_processes(hub.process.pid)
            cpu0 = {u: _cpu_s(boxes[u]) for u in names} | {k: _cpu_s(v) for k, v in own.items()}
            log(f"load: kernels set up; running the loop in all {users} kernels for {seconds:.0f} s ...")
            comm0 = {s.user: s.comm_messages for s in sessions}
            applied0 = {s.user: s.frames_applied for s in sessions}
            me, machine0 = psutil.Process(), psutil.cpu_times()
            client0 = sum(me.cpu_times()[:2])
            with Sampler(hub.process.pid, metric) as during:
                loops = _in_parallel(lambda s: json.loads(s.execute(LOOP.format(seconds=float(seconds), view=bool(view)),
                                                                    seconds + 120).strip().splitlines()[-1]),
                                     sessions, seconds + 130)
            boxes, own = sandboxes(hub.process.pid), hub_processes(hub.process.pid)
            cpu1 = {u: _cpu_s(boxes[u]) for u in names} | {k: _cpu_s(v) for k, v in own.items()}
            loop_s = max(loop["elapsed_s"] for loop in loops)
            machine1, client1 = psutil.cpu_times(), sum(me.cpu_times()[:2])
        finally:
            for s in sessions:
                s.close()
        rate_hz = setups[0]["rate_hz"]
        report["rate_hz"] = rate_hz
        report["per_user"] = {}
        for s, setup, loop in zip(sessions, setups, loops):
            u = s.user
            report["per_user"][u] = {
                "start_s": start_s[u], "idle_mb": idle.users.get(u), "loop_mb": during.users.get(u),
                "idle_rss_mb": idle.users_rss.get(u), "loop_rss_mb": during.users_rss.get(u),
                "sandbox_cpu_ms_per_step": 1e3 * (cpu1[u] - cpu0[u]) / max(1, loop["steps"]),
                "steps_per_s": loop["steps"] / loop["elapsed_s"], "late_steps": loop["late"],
                "step_ms_median": loop["step_ms_median"], "step_ms_p95": loop["step_ms_p95"],
                "sandbox_cpu_cores": (cpu1[u] - cpu0[u]) / loop["elapsed_s"],
                "kernel_cpu_cores": loop["kernel_cpu_s"] / loop["elapsed_s"],
                "viewer_messages_received_per_s": (s.comm_messages - comm0[u]) / loop["elapsed_s"],
                "frames_applied_per_s": (s.frames_applied - applied0[u]) / loop["elapsed_s"],
                "decode_errors": s.decode_errors,
                "viewer_batches_sent": loop["batches_sent"], "viewer_frames_sent": loop.get("frames_sent", 0),
                "viewer_messages_sent_per_s": (loop["batches_sent"] + loop.get("frames_sent", 0)) / loop["elapsed_s"]}
        report["hub_memory_mb_idle"] = idle.hub
        report["hub_memory_mb_loop"] = during.hub
        report["hub_cpu_cores_loop"] = {k: (cpu1[k] - cpu0[k]) / loop_s for k in own}
        # this process plays the N browsers (WebSocket readers) and the sampler: not a hub machine's cost
        report["client_cpu_cores_loop"] = (client1 - client0) / loop_s
        busy = sum(machine1) - sum(machine0) - (machine1.idle - machine0.idle) - (machine1.iowait - machine0.iowait)
        report["machine_cpu_busy_cores_loop"] = busy / loop_s
        report["load_avg_during_loop_max"] = max(during.load_1min)
        report["load_avg_end"] = os.getloadavg()
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        if hub is not None:
            log("load: stopping the hub and every server ...")
            tree = processes.descendants(hub.process.pid)
            tree[hub.process.pid] = 0
            t0 = time.monotonic()
            report["killed_after_stop"] = hub.stop(timeout_s=120)
            report["stop_s"] = time.monotonic() - t0
            tree.pop(hub.process.pid)
            report["left_processes"] = processes.alive(tree) + _running_from(scratch)
            log(f"load: stopped in {report['stop_s']:.0f} s; processes left: {report['left_processes'] or 'none'}")
        hub_log = scratch / "state" / "jupyterhub.log"
        if "per_user" not in report and hub_log.is_file():  # it failed: the hub's own words say why
            log("load: the end of the hub's log:\n" + hub_log.read_text(errors="replace")[-3000:])
        if keep_logs is not None and hub_log.is_file():  # the servers' and kernels' output is in it too
            keep_logs.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(hub_log, keep_logs / f"hub-{users}.log")
            report["hub_log"] = str(keep_logs / f"hub-{users}.log")
        shutil.rmtree(scratch, ignore_errors=True)
    report["summary"] = summarise(report)
    return report


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def _running_from(folder: Path) -> list[int]:
    """Any process anywhere whose command line names ``folder`` (the hub's state, the environment snapshot)."""
    found = []
    for p in psutil.process_iter(["cmdline"]):
        if p.pid != os.getpid() and str(folder) in " ".join(p.info["cmdline"] or []):
            found.append(p.pid)
    return found


def _other_hubs() -> int:
    """JupyterHub processes already running on the machine (a colleague's tests share the cores)."""
    return sum(1 for p in psutil.process_iter(["cmdline"])
               if "jupyterhub" in " ".join(p.info["cmdline"] or []) and "-f" in (p.info["cmdline"] or []))


def summarise(report: dict) -> dict:
    """The figures of ``docs/deploy.md``'s table: medians and extremes over the users."""
    per = list(report.get("per_user", {}).values())
    if not per:
        return {}

    def col(key):
        return [p[key] for p in per if p[key] is not None]

    return {"start_s_median": statistics.median(col("start_s")), "start_s_max": max(col("start_s")),
            "idle_mb_median": statistics.median(col("idle_mb")), "loop_mb_median": statistics.median(col("loop_mb")),
            "loop_mb_max": max(col("loop_mb")), "loop_rss_mb_median": statistics.median(col("loop_rss_mb")),
            "idle_rss_mb_median": statistics.median(col("idle_rss_mb")), "steps_per_s_min": min(col("steps_per_s")),
            "cpu_ms_per_step_median": statistics.median(col("sandbox_cpu_ms_per_step")),
            "client_cpu_cores": report["client_cpu_cores_loop"],
            "machine_cpu_busy_cores": report["machine_cpu_busy_cores_loop"],
            "steps_per_s_median": statistics.median(col("steps_per_s")),
            "frames_applied_per_s_median": statistics.median(col("frames_applied_per_s")),
            "frames_applied_per_s_min": min(col("frames_applied_per_s")),
            "step_ms_median": statistics.median(col("step_ms_median")),
            "step_ms_p95_max": max(col("step_ms_p95")),
            "kernel_cpu_cores_median": statistics.median(col("kernel_cpu_cores")),
            "cpu_cores_per_user_median": statistics.median(col("sandbox_cpu_cores")),
            "hub_cpu_cores": {k: round(v, 2) for k, v in report["hub_cpu_cores_loop"].items()},
            "hub_mb": {k: round(v) for k, v in report["hub_memory_mb_loop"].items()},
            "load_avg_loop_max": report["load_avg_during_loop_max"]}


def print_report(report: dict) -> None:
    rate = report["rate_hz"]
    print(f"\nN = {report['users']}{'' if report.get('view', True) else ' (no viewer.show)'}: hub start {report['hub_start_s']:.0f} s, loop {report['seconds']:.0f} s at "
          f"{rate:.0f} Hz, memory = {report['memory_metric'].upper()}, load average at start "
          f"{report['load_avg_start'][0]:.1f}, max during the loop {report['load_avg_during_loop_max']:.1f}, "
          f"other hubs running: {report['other_hubs']}")
    print(f"{'user':6s} {'start s':>8s} {'idle MB':>8s} {'loop MB':>8s} {'steps/s':>8s} {'late':>5s} "
          f"{'step ms':>8s} {'p95 ms':>7s} {'CPU':>5s} {'kernel':>6s} {'msgs/s':>7s} {'frames/s':>8s} {'RSS MB':>7s} "
          f"{'CPU ms/step':>11s}")
    for user, p in sorted(report["per_user"].items()):
        print(f"{user:6s} {p['start_s']:8.1f} {p['idle_mb']:8.0f} {p['loop_mb']:8.0f} {p['steps_per_s']:8.1f} "
              f"{p['late_steps']:5d} {p['step_ms_median']:8.2f} {p['step_ms_p95']:7.2f} {p['sandbox_cpu_cores']:5.2f} "
              f"{p['kernel_cpu_cores']:6.2f} {p['viewer_messages_received_per_s']:7.1f} {p['frames_applied_per_s']:8.1f} "
              f"{p['loop_rss_mb']:7.0f} {p['sandbox_cpu_ms_per_step']:11.2f}")
    hub, cpu = report["hub_memory_mb_loop"], report["hub_cpu_cores_loop"]
    print("hub's own processes during the loop: " + ", ".join(f"{k} {v:.0f} MB, {cpu[k]:.2f} CPU"
                                                              for k, v in hub.items()))
    print(f"CPU in use on the machine during the loop: {report['machine_cpu_busy_cores_loop']:.2f} of "
          f"{report['cpus']} cores, {report['client_cpu_cores_loop']:.2f} of them this client (the N 'browsers')")
    print(f"stopped in {report['stop_s']:.0f} s; processes left: {report['left_processes'] or 'none'}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--users", type=int, action="append", required=True, help="N (repeat for several runs)")
    parser.add_argument("--seconds", type=float, default=30.0, help="how long each user's loop runs")
    parser.add_argument("--cache", type=Path, default=None, help="the students' environment cache")
    parser.add_argument("--source", type=Path, default=None, help="course folder (default: a snapshot of this one)")
    parser.add_argument("--spawn-timeout", type=float, default=120.0, help="seconds per server start")
    parser.add_argument("--json", type=Path, default=None, help="write every run's report here")
    parser.add_argument("--keep-logs", type=Path, default=None, help="keep each N's hub log here (hub-N.log)")
    parser.add_argument("--no-view", action="store_true",
                        help="the same loop without viewer.show (the view's share of the cost is the difference)")
    args = parser.parse_args(argv)
    reports = []
    scratch = Path(tempfile.mkdtemp(prefix="umirobot-hub-load-source-"))
    try:
        # one snapshot for every N: the working tree may change meanwhile, and each change reinstalls the package
        source = args.source or copy_source(ROOT, scratch / "course")
        for n in args.users:
            report = run_load_test(n, args.seconds, args.cache, source, args.spawn_timeout, view=not args.no_view,
                                   keep_logs=args.keep_logs)
            print_report(report)
            reports.append(report)
            if args.json:
                args.json.write_text(json.dumps(reports, indent=1, default=float))
    except LoadTestError as error:
        print(f"load test failed: {error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("load test interrupted; the hub and its servers were stopped", file=sys.stderr)
        return 130
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    bad = [r["users"] for r in reports if r["left_processes"]]
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
