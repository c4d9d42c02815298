"""The live view's cost: frames per second delivered and CPU per frame, for both transports.

Run: ``python benchmarks/bench_viz.py [--frames 600] [--seconds 5] [--lab]``

A control loop calls ``viewer.show(q)`` at the firmware's 84 Hz; the viewer
draws at most ``max_fps`` (30) frames a second (umirobot_edu/viz/pacing.py),
each one message with the transforms that changed (umirobot_edu/viz/frames.py).
For the meshcat server and the widget channel it reports:

* ``show`` per call (microseconds): what the loop pays per step;
* frames per second sent during a loop paced at 84 Hz for ``--seconds``, and
  the process CPU of that loop (cores) beside the same loop without a view;
* CPU per frame: ``--frames`` frames each forced out (``flush()``), the
  kernel's process time per frame, and the meshcat server process's;
* with a headless Chromium (Playwright, ``/usr/bin/chromium``) on the
  server's page, and with ``--lab`` the widget view in JupyterLab: the
  frames per second the page applied during the 84 Hz loop.

It also runs against the viewer before frames (``PYTHONPATH`` at an older
checkout: every ``show`` was one message then), for the before/after figures
of ``docs/deploy.md``.
"""
from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import secrets
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
import warnings
from pathlib import Path

import numpy as np

from umirobot_edu.viz.viewer import ROOT, Viewer

CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--disable-quic",
                 "--no-first-run", "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def trajectory(n: int) -> np.ndarray:
    t = np.linspace(0, 2 * np.pi, n)
    return np.column_stack([0.8 * np.sin(t), 0.4 * np.sin(2 * t), 0.6 * np.cos(t), 0.5 * np.sin(3 * t), 0.7 * np.cos(2 * t)])


RATE_HZ = 84.0  # the firmware's loop rate: lecture 12's last loop


def gripper_at(k: int) -> float:
    return float(np.sin(k / 10))


def frames_sent(viewer: Viewer) -> int:
    """Frames delivered so far; before frames, every show() was one (counted by the caller)."""
    return getattr(viewer, "frames_sent", -1)


def flush(viewer: Viewer) -> None:
    if hasattr(viewer, "flush"):
        viewer.flush()


def show_us(viewer: Viewer, Q: np.ndarray) -> float:
    """Microseconds per show() call, back to back (the frames go out on the pacer's thread)."""
    start = time.perf_counter()
    for k, q in enumerate(Q):
        viewer.show(q, gripper=gripper_at(k))
    took = time.perf_counter() - start
    flush(viewer)
    return 1e6 * took / len(Q)


def paced_loop(viewer: Viewer | None, Q: np.ndarray, seconds: float) -> dict:
    """show() at 84 Hz on the wall clock for ``seconds``: steps, frames sent per second, process CPU in cores."""
    f0 = frames_sent(viewer) if viewer is not None else 0
    cpu0, t0 = time.process_time(), time.perf_counter()
    next_t, k = t0, 0
    while time.perf_counter() - t0 < seconds:
        if viewer is not None:
            viewer.show(Q[k % len(Q)], gripper=gripper_at(k))
        k += 1
        next_t += 1 / RATE_HZ
        time.sleep(max(0.0, next_t - time.perf_counter()))
    if viewer is not None:
        flush(viewer)
    wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    sent = (frames_sent(viewer) - f0) if viewer is not None and f0 >= 0 else (k if viewer is not None else 0)
    return {"steps": k, "wall_s": wall, "frames_per_s": sent / wall, "cpu_cores": cpu / wall}


def cpu_per_frame(viewer: Viewer, Q: np.ndarray, server_pid: int | None = None) -> tuple[float, float | None]:
    """(kernel ms, server process ms) of CPU per whole-arm frame, each frame forced out at once."""
    import psutil

    server = psutil.Process(server_pid) if server_pid else None
    s0 = sum(server.cpu_times()[:2]) if server else 0.0
    cpu0 = time.process_time()
    for k, q in enumerate(Q):
        viewer.show(q, gripper=gripper_at(k))
        flush(viewer)
    kernel = time.process_time() - cpu0
    if server_pid and hasattr(viewer.sink, "request"):
        viewer.sink.request([b"clients"])  # the server has handled every frame
    served = (sum(server.cpu_times()[:2]) - s0) if server else None
    return 1e3 * kernel / len(Q), (1e3 * served / len(Q) if served is not None else None)


def bench_meshcat_reference(viewer: Viewer, Q: np.ndarray) -> float:
    """meshcat-python's API: one set_transform round trip per node (frames per second, back to back)."""
    with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
        warnings.simplefilter("ignore")
        import meshcat

        vis = meshcat.Visualizer(zmq_url=viewer.sink.zmq_url)
    nodes = [vis[f"{ROOT}/arm/f{i}"] for i in range(1, 6)]
    left, right = vis[f"{ROOT}/arm/f5/finger_l"], vis[f"{ROOT}/arm/f5/finger_r"]
    model, robot = viewer.model, viewer.robot
    start = time.perf_counter()
    for k, q in enumerate(Q):
        F = robot.frames(q)
        for i, node in enumerate(nodes, start=1):
            node.set_transform(F[i])
        fl, fr = model.finger_transforms(gripper_at(k))
        left.set_transform(fl)
        right.set_transform(fr)
    fps = len(Q) / (time.perf_counter() - start)
    vis.window.zmq_socket.close(linger=0)
    return fps


WIDGET_CELL = """\
import json, time
import numpy as np
from umirobot_edu.viz.viewer import Viewer
viewer = Viewer(mode="widget")
viewer
"""
DRAW_CELL = """\
Q = np.array({Q})
t0 = time.time(); cpu0 = time.process_time(); next_t = time.perf_counter(); k = 0
while time.time() - t0 < {seconds!r}:
    viewer.show(Q[k % len(Q)], gripper=float(np.sin(k / 10)))
    k += 1
    next_t += 1 / 84
    time.sleep(max(0.0, next_t - time.perf_counter()))
viewer.flush() if hasattr(viewer, "flush") else None
open("sent.json", "w").write(json.dumps({{"t0": t0, "t1": time.time(), "steps": k, "cpu_s": time.process_time() - cpu0,
                                         "frames": getattr(viewer, "frames_sent", k)}}))
"""


def bench_widget_sink(Q: np.ndarray, seconds: float) -> dict:
    """The widget channel with no front end: show() per call, the 84 Hz loop, CPU per frame (kernel side)."""
    from umirobot_edu.ui.widget_view import widget_viewer

    with widget_viewer() as viewer:
        show_us(viewer, Q[:50])
        out = {"show_us": show_us(viewer, Q), **paced_loop(viewer, Q, seconds)}
        out["kernel_ms_per_frame"], _ = cpu_per_frame(viewer, Q)
        return out


def bench_widget_in_lab(Q: np.ndarray, chromium: str, seconds: float) -> dict:
    """The widget view in JupyterLab + headless Chromium: the 84 Hz loop's frames sent and applied by the page."""
    import nbformat
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as tmp:
        tmp_path = Path(tmp)
        nbdir = tmp_path / "nb"
        nbdir.mkdir()
        spec = tmp_path / "data" / "kernels" / "bench"
        spec.mkdir(parents=True)
        (spec / "kernel.json").write_text(json.dumps({
            "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
            "display_name": "bench", "language": "python"}))
        nb = nbformat.v4.new_notebook()
        nb.cells = [nbformat.v4.new_code_cell(WIDGET_CELL), nbformat.v4.new_code_cell(DRAW_CELL.format(Q=Q.tolist(), seconds=seconds))]
        nb.metadata["kernelspec"] = {"name": "bench", "display_name": "bench", "language": "python"}
        nbformat.write(nb, nbdir / "bench.ipynb")
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        token = secrets.token_hex(16)
        env = dict(os.environ, JUPYTER_CONFIG_DIR=str(tmp_path / "config"), JUPYTER_DATA_DIR=str(tmp_path / "data"),
                   JUPYTER_RUNTIME_DIR=str(tmp_path / "runtime"), JUPYTERLAB_WORKSPACES_DIR=str(tmp_path / "ws"))
        proc = subprocess.Popen(
            [sys.executable, "-m", "jupyterlab", "--no-browser", "--ServerApp.ip=127.0.0.1", f"--ServerApp.port={port}",
             "--ServerApp.port_retries=0", f"--IdentityProvider.token={token}", f"--ServerApp.root_dir={nbdir}",
             "--LabApp.expose_app_in_browser=True", "--LabApp.news_url=",
             "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate"]
            + (["--allow-root"] if hasattr(os, "geteuid") and os.geteuid() == 0 else []),
            cwd=nbdir, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
        url = f"http://127.0.0.1:{port}"
        try:
            deadline = time.monotonic() + 120
            while True:
                try:
                    urllib.request.urlopen(f"{url}/api/status?token={token}", timeout=5).close()
                    break
                except OSError:
                    if time.monotonic() > deadline or proc.poll() is not None:
                        raise RuntimeError("JupyterLab did not start") from None
                    time.sleep(0.2)
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
                page = browser.new_page(viewport={"width": 1000, "height": 900})
                page.set_default_timeout(120000)
                page.goto(f"{url}/lab/tree/bench.ipynb?token={token}")
                page.wait_for_function("""() => { const w = window.jupyterapp && window.jupyterapp.shell.currentWidget;
                    const k = w && w.sessionContext && w.sessionContext.session && w.sessionContext.session.kernel;
                    return k && k.connectionStatus === 'connected' && k.status === 'idle'; }""")
                run = """(i) => { const nb = window.jupyterapp.shell.currentWidget; nb.content.activeCellIndex = i;
                                  return window.jupyterapp.commands.execute('notebook:run-cell'); }"""
                page.evaluate(run, 0)
                page.locator(".umirobot-widget-view[data-ready='1']").wait_for()
                counter = ("() => { const d = document.querySelector('.umirobot-widget-view').dataset;"
                           " return Number(d.frames ?? d.batches); }")
                base = int(page.evaluate(counter))
                page.evaluate(run, 1)
                while not (nbdir / "sent.json").exists():
                    page.wait_for_timeout(100)
                page.wait_for_timeout(500)  # the frames still on their way
                applied = int(page.evaluate(counter)) - base
                browser.close()
            sent = json.loads((nbdir / "sent.json").read_text())
            wall = sent["t1"] - sent["t0"]
            return {"steps_per_s": sent["steps"] / wall, "frames_per_s": sent["frames"] / wall,
                    "applied_per_s": applied / wall, "cpu_cores": sent["cpu_s"] / wall}
        finally:
            os.killpg(proc.pid, 15)
            proc.wait(timeout=30)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=600, help="frames for show() and CPU per frame")
    parser.add_argument("--seconds", type=float, default=5.0, help="length of the 84 Hz loop")
    parser.add_argument("--lab", action="store_true", help="also run the widget view in JupyterLab + Chromium")
    parser.add_argument("--json", type=Path, default=None, help="write the figures here")
    args = parser.parse_args(argv)
    import umirobot_edu

    Q = trajectory(args.frames)
    out: dict = {"library": str(Path(umirobot_edu.__file__).parent), "paced": hasattr(Viewer, "flush"),
                 "load_avg_start": os.getloadavg()}
    out["no view"] = paced_loop(None, Q, args.seconds)
    with Viewer(new_server=True, mode="local") as viewer:
        show_us(viewer, Q[:50])  # warm up
        server = {"show_us": show_us(viewer, Q), **paced_loop(viewer, Q, args.seconds)}
        server["kernel_ms_per_frame"], server["server_ms_per_frame"] = cpu_per_frame(viewer, Q, viewer.server_pid)
        server["meshcat_per_node_fps"] = bench_meshcat_reference(viewer, Q)
        out["meshcat server"] = server
        chromium = shutil.which("chromium")
        try:
            from playwright.sync_api import sync_playwright
        except ImportError:
            sync_playwright = None
        if chromium and sync_playwright:
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
                page = browser.new_page(viewport={"width": 800, "height": 600})
                page.goto(viewer.web_url)
                page.wait_for_function("viewer.connection && viewer.connection.readyState === 1")
                counter = "() => window.umirobotFrames ?? viewer.num_messages_received / 7"  # 7 per frame before
                page.wait_for_timeout(300)
                base = page.evaluate(counter)
                run = paced_loop(viewer, Q, args.seconds)
                page.wait_for_timeout(500)  # the frames still on their way
                end = page.evaluate(counter)
                run["applied_per_s"] = (end - base) / run["wall_s"]
                run["page_counter"] = [base, end]
                out["meshcat server + Chromium"] = run
                browser.close()
        else:
            print("(no Chromium/Playwright: skipping the connected-browser run; apt-get install -y chromium)")
    out["widget sink, no front end"] = bench_widget_sink(Q, args.seconds)
    if args.lab and shutil.which("chromium"):
        out["widget in JupyterLab + Chromium"] = bench_widget_in_lab(Q, shutil.which("chromium"), args.seconds)
    out["load_avg_end"] = os.getloadavg()

    print(f"library: {out['library']} ({'frames at max_fps' if out['paced'] else 'one message per show'}); "
          f"loop at {RATE_HZ:.0f} Hz for {args.seconds:.0f} s; load average {out['load_avg_start'][0]:.1f} "
          f"-> {out['load_avg_end'][0]:.1f}")
    print(f"{'':34s} {'show us':>8s} {'frames/s sent':>13s} {'applied':>8s} {'loop CPU':>8s} "
          f"{'kernel ms/frame':>15s} {'server ms/frame':>15s}")
    base_cpu = out["no view"]["cpu_cores"]
    for name, r in out.items():
        if not isinstance(r, dict) or name == "no view":
            continue
        fmt = lambda key, f: (f.format(r[key]) if r.get(key) is not None else "-")  # noqa: E731
        print(f"{name:34s} {fmt('show_us', '{:8.1f}'):>8s} {fmt('frames_per_s', '{:13.1f}'):>13s} "
              f"{fmt('applied_per_s', '{:8.1f}'):>8s} {fmt('cpu_cores', '{:8.3f}'):>8s} "
              f"{fmt('kernel_ms_per_frame', '{:15.3f}'):>15s} {fmt('server_ms_per_frame', '{:15.3f}'):>15s}")
    print(f"(the same loop without a view: {base_cpu:.3f} cores; meshcat-python, one request per node: "
          f"{out['meshcat server']['meshcat_per_node_fps']:.0f} frames/s back to back)")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
