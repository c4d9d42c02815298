"""Frames per second of whole-arm updates in the meshcat viewer (target: >= 60).

Run: ``python benchmarks/bench_viz.py [--frames 600]``

Measures, in one process and against the same server:

* ``Viewer.show(q)``: one batched request per frame (5 DH frames + 2 fingers);
* the reference: meshcat-python's own ``Visualizer`` connected to the same
  server, one ``set_transform`` request per node (7 per frame);

first with no browser, then with a headless Chromium (Playwright, Debian's
``/usr/bin/chromium``) connected, where it also reports the rate at which
the browser received whole frames (its WebSocket message counter).

Then the widget transport (``Viewer(mode="widget")``, :mod:`umirobot_edu.ui.widget_view`):
``Viewer.show`` into a :class:`WidgetSink` with no front end (the packing
cost), and, with ``--lab``, for real: JupyterLab on loopback, the widget view
in headless Chromium, a cell drawing the frames; it reports the kernel's send
rate and the rate at which the browser received whole frames (the view's
batch counter), i.e. through the kernel's iopub, the Jupyter server and its
WebSocket.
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


def bench_viewer(viewer: Viewer, Q: np.ndarray) -> float:
    start = time.perf_counter()
    for k, q in enumerate(Q):
        viewer.show(q, gripper=float(np.sin(k / 10)))
    return len(Q) / (time.perf_counter() - start)


def bench_meshcat_reference(viewer: Viewer, Q: np.ndarray) -> float:
    """meshcat-python's API: one set_transform round trip per node."""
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
        fl, fr = model.finger_transforms(float(np.sin(k / 10)))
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
t0 = time.time()
for k, q in enumerate(Q):
    viewer.show(q, gripper=float(np.sin(k / 10)))
open("sent.json", "w").write(json.dumps({{"t0": t0, "t1": time.time(), "n": len(Q)}}))
"""


def bench_widget_sink(Q: np.ndarray) -> float:
    """Viewer.show into a WidgetSink with no front end: packing and the comm call, nothing delivered."""
    from umirobot_edu.ui.widget_view import widget_viewer

    with widget_viewer() as viewer:
        bench_viewer(viewer, Q[:50])
        return bench_viewer(viewer, Q)


def bench_widget_in_lab(Q: np.ndarray, chromium: str) -> tuple[float, float]:
    """(kernel send rate, browser receive rate) of the widget view in JupyterLab + headless Chromium."""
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
        nb.cells = [nbformat.v4.new_code_cell(WIDGET_CELL), nbformat.v4.new_code_cell(DRAW_CELL.format(Q=Q.tolist()))]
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
                base = int(page.evaluate("() => Number(document.querySelector('.umirobot-widget-view').dataset.batches)"))
                page.evaluate(run, 1)
                page.wait_for_function(f"() => Number(document.querySelector('.umirobot-widget-view')"
                                       f".dataset.batches) >= {base + len(Q)}", polling=5)
                got = time.time()
                browser.close()
            while not (nbdir / "sent.json").exists():
                time.sleep(0.05)
            sent = json.loads((nbdir / "sent.json").read_text())
            return sent["n"] / (sent["t1"] - sent["t0"]), sent["n"] / (got - sent["t0"])
        finally:
            os.killpg(proc.pid, 15)
            proc.wait(timeout=30)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=600)
    parser.add_argument("--lab", action="store_true", help="also run the widget view in JupyterLab + Chromium")
    args = parser.parse_args(argv)
    Q = trajectory(args.frames)
    rows = []
    with Viewer(new_server=True) as viewer:
        bench_viewer(viewer, Q[:50])  # warm up
        rows.append(("no browser", bench_viewer(viewer, Q), bench_meshcat_reference(viewer, Q), None))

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
                bench_viewer(viewer, Q[:50])
                page.wait_for_timeout(500)
                n0 = page.evaluate("viewer.num_messages_received")
                t0 = time.perf_counter()
                ours = bench_viewer(viewer, Q)
                expected = n0 + 7 * len(Q)  # every frame: 5 DH frames + 2 fingers
                page.wait_for_function(f"viewer.num_messages_received >= {expected}", timeout=120000)
                delivered = len(Q) / (time.perf_counter() - t0)
                reference = bench_meshcat_reference(viewer, Q)
                rows.append(("headless Chromium connected", ours, reference, delivered))
                browser.close()
        else:
            print("(no Chromium/Playwright: skipping the connected-browser run; apt-get install -y chromium)")

    widget_rows = [("widget sink, no front end", bench_widget_sink(Q), None)]
    chromium = shutil.which("chromium")
    if args.lab and chromium:
        sent, got = bench_widget_in_lab(Q, chromium)
        widget_rows.append(("widget in JupyterLab+Chromium", sent, got))
    elif args.lab:
        print("(no Chromium: skipping the JupyterLab widget run; apt-get install -y chromium)")

    print(f"whole-arm updates, {args.frames} frames (target >= 60 fps)")
    print(f"{'':30s} {'Viewer.show':>12s} {'meshcat per-node':>17s} {'ratio':>6s} {'browser got':>12s}")
    for name, ours, ref, got in rows:
        got_s = f"{got:9.0f} fps" if got else "-"
        print(f"{name:30s} {ours:8.0f} fps {ref:13.0f} fps {ours / ref:5.1f}x {got_s:>12s}")
    print(f"{'widget transport':30s} {'Viewer.show':>12s} {'':>17s} {'':>6s} {'browser got':>12s}")
    for name, ours, got in widget_rows:
        got_s = f"{got:9.0f} fps" if got else "-"
        print(f"{name:30s} {ours:8.0f} fps {'':>17s} {'':>6s} {got_s:>12s}")
    worst = min(r[1] for r in rows)
    print(f"slowest Viewer.show rate: {worst:.0f} fps -> {'meets' if worst >= 60 else 'MISSES'} the 60 fps target")
    return 0 if worst >= 60 else 1


if __name__ == "__main__":
    sys.exit(main())
