"""Frames per second of whole-arm updates in the meshcat viewer (target: >= 60).

Run: ``python benchmarks/bench_viz.py [--frames 600]``

Measures, in one process and against the same server:

* ``Viewer.show(q)``: one batched request per frame (5 DH frames + 2 fingers);
* the reference: meshcat-python's own ``Visualizer`` connected to the same
  server, one ``set_transform`` request per node (7 per frame);

first with no browser, then with a headless Chromium (Playwright, Debian's
``/usr/bin/chromium``) connected, where it also reports the rate at which
the browser received whole frames (its WebSocket message counter).
"""
from __future__ import annotations

import argparse
import contextlib
import io
import shutil
import sys
import time
import warnings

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

        vis = meshcat.Visualizer(zmq_url=viewer._server.zmq_url)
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=600)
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

    print(f"whole-arm updates, {args.frames} frames (target >= 60 fps)")
    print(f"{'':30s} {'Viewer.show':>12s} {'meshcat per-node':>17s} {'ratio':>6s} {'browser got':>12s}")
    for name, ours, ref, got in rows:
        got_s = f"{got:9.0f} fps" if got else "-"
        print(f"{name:30s} {ours:8.0f} fps {ref:13.0f} fps {ours / ref:5.1f}x {got_s:>12s}")
    worst = min(r[1] for r in rows)
    print(f"slowest Viewer.show rate: {worst:.0f} fps -> {'meets' if worst >= 60 else 'MISSES'} the 60 fps target")
    return 0 if worst >= 60 else 1


if __name__ == "__main__":
    sys.exit(main())
