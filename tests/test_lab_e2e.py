"""End to end: JupyterLab + Chromium + the control panel on a simulated arm.

Starts JupyterLab on loopback (free port, random token, a temporary notebook
folder and Jupyter dirs), opens a notebook that shows
``ControlPanel(connect("sim"))`` in Debian's Chromium driven by Playwright,
runs its cells, moves joint slider q0 with the keyboard and by typing into the
slider's readout, and checks that the simulated arm's target (and its slewed
servo angle, in real time) followed. The notebook's kernel writes the arm's
state to ``state.json`` every 50 ms; a last cell prints it in the page too.

Needs ``chromium`` (Debian: ``apt-get install -y chromium``) and the Python
``playwright`` package (its own browser download is not used). In CI
(``CI=true``) a missing tool fails the test; elsewhere it is skipped.
JupyterLab and its kernel are always stopped at the end.

A last test opens the course index in JupyterLab started with the launcher's
command on a synced workspace, waits for JupyterLab's autosave, syncs a
changed index and sees the change in the file and the reloaded page.
"""
from __future__ import annotations

import importlib.util
import json
import os
import secrets
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import nbformat
import pytest
from conftest import require_tool

from umirobot_edu.course import launcher as course

REPO = Path(__file__).resolve().parents[1]
CHROMIUM = "/usr/bin/chromium"
#: The flags that worked for headless Chromium on these machines (toolchain notes).
CHROMIUM_ARGS = [
    "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]
DEADLINE_S = 120.0  # JupyterLab's first page load on two busy cores is slow; this only bounds a hang

SETUP = """\
import json, os, threading
from umirobot_edu import connect
from umirobot_edu.ui.panel import ControlPanel

arm = connect("sim")
panel = ControlPanel(arm)

def _write_state(stop=threading.Event()):
    # the test polls this file: the arm's target and its slewed servos
    while not stop.wait(0.05):
        try:
            target = arm.target_degrees
            state = {"target": None if target is None else target.tolist(),
                     "servos": arm.read().servo_degrees.tolist(), "loops": arm.loops}
        except Exception as exc:
            state = {"error": repr(exc)}
        with open("state.tmp", "w") as f:
            json.dump(state, f)
        os.replace("state.tmp", "state.json")

threading.Thread(target=_write_state, daemon=True).start()
"""
SHOW = "panel"
PRINT = 'print("TARGET", arm.target_degrees.tolist() if arm.target_degrees is not None else None)'


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_until(predicate, what: str, timeout: float = DEADLINE_S, proc=None, log: Path | None = None):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"JupyterLab exited ({proc.returncode}) while waiting for {what}:\n{log.read_text()[-3000:]}")
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def read_state(path: Path):
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


@pytest.fixture
def lab(tmp_path):
    """A JupyterLab server on loopback; yields (url, token, notebook dir); kills it and its kernels after."""
    require_tool(Path(CHROMIUM).exists(), f"Debian's Chromium ({CHROMIUM})", "apt-get install -y chromium")
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        require_tool(False, "Python playwright", "pip install playwright")
    try:
        import psutil
    except ImportError:
        require_tool(False, "psutil (to stop JupyterLab's kernels)", "pip install psutil")
    nbdir = tmp_path / "notebooks"
    nbdir.mkdir()
    # a kernelspec of this very interpreter, so the kernel sees the package under test
    spec_dir = tmp_path / "data" / "kernels" / "umirobot-e2e"
    spec_dir.mkdir(parents=True)
    (spec_dir / "kernel.json").write_text(json.dumps({
        "argv": [sys.executable, "-m", "ipykernel_launcher", "-f", "{connection_file}"],
        "display_name": "umirobot e2e", "language": "python",
    }))
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_code_cell(src) for src in (SETUP, SHOW, PRINT)]
    nb.metadata["kernelspec"] = {"name": "umirobot-e2e", "display_name": "umirobot e2e", "language": "python"}
    nbformat.write(nb, nbdir / "panel.ipynb")

    # no "get Jupyter news?" pop-up over the page (and no fetch: the test runs offline)
    notification = tmp_path / "lab-settings" / "@jupyterlab" / "apputils-extension" / "notification.jupyterlab-settings"
    notification.parent.mkdir(parents=True)
    notification.write_text(json.dumps({"fetchNews": "false", "checkForUpdates": False}))

    port, token = free_port(), secrets.token_hex(16)
    env = dict(os.environ)
    env.update({
        "JUPYTER_CONFIG_DIR": str(tmp_path / "config"),
        "JUPYTER_DATA_DIR": str(tmp_path / "data"),
        "JUPYTER_RUNTIME_DIR": str(tmp_path / "runtime"),
        "JUPYTERLAB_SETTINGS_DIR": str(tmp_path / "lab-settings"),
        "JUPYTERLAB_WORKSPACES_DIR": str(tmp_path / "lab-workspaces"),
        "PYTHONPATH": os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH")])),
    })
    log = tmp_path / "jupyterlab.log"
    with open(log, "wb") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "jupyterlab", "--no-browser", "--ServerApp.ip=127.0.0.1",
             f"--ServerApp.port={port}", "--ServerApp.port_retries=0", f"--IdentityProvider.token={token}",
             f"--ServerApp.root_dir={nbdir}", "--LabApp.expose_app_in_browser=True", "--LabApp.news_url=",
             "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate",
             "--LabApp.extension_manager=readonly", "--ServerApp.terminals_enabled=False"]
            + (["--allow-root"] if hasattr(os, "geteuid") and os.geteuid() == 0 else []),
            cwd=nbdir, env=env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True,
        )
    url = f"http://127.0.0.1:{port}"
    server = psutil.Process(proc.pid)
    seen = set()
    try:
        def up():
            try:
                with urllib.request.urlopen(f"{url}/api/status?token={token}", timeout=5) as r:
                    return r.status == 200
            except OSError:
                return False

        wait_until(up, "JupyterLab to answer", proc=proc, log=log)
        yield url, token, nbdir, lambda: seen.update(server.children(recursive=True))
    finally:
        try:
            seen.update(server.children(recursive=True))  # the kernels
        except psutil.Error:
            pass
        try:
            req = urllib.request.Request(f"{url}/api/kernels?token={token}")
            with urllib.request.urlopen(req, timeout=5) as r:
                for k in json.loads(r.read()):
                    urllib.request.urlopen(urllib.request.Request(
                        f"{url}/api/kernels/{k['id']}?token={token}", method="DELETE"), timeout=10).close()
        except OSError:
            pass  # the server may already be gone; the kill below still happens
        _stop_lab(proc, seen, lambda: proc.send_signal(signal.SIGTERM))


def _stop_lab(proc, seen: set, terminate) -> None:
    """Stop JupyterLab (``terminate``, then SIGKILL to its group after 20 s) and every process seen under it."""
    import psutil  # checked by the fixtures

    if proc.poll() is None:
        terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
    gone, alive = psutil.wait_procs(list(seen), timeout=10)
    for p in alive:
        p.kill()
    psutil.wait_procs(alive, timeout=10)


def _open_in_lab(page, url: str, token: str, path: str) -> None:
    """Open ``path`` in JupyterLab and wait until its kernel is connected and idle."""
    page.goto(f"{url}/lab/tree/{path}?token={token}")
    page.wait_for_function(
        """() => {
            const w = window.jupyterapp && window.jupyterapp.shell.currentWidget;
            const k = w && w.sessionContext && w.sessionContext.session && w.sessionContext.session.kernel;
            return k && k.connectionStatus === 'connected' && k.status === 'idle';
        }"""
    )


def test_slider_in_jupyterlab_moves_the_simulated_arm(lab, tmp_path):
    from playwright.sync_api import sync_playwright  # checked by the fixture
    url, token, nbdir, note_children = lab
    state_file = nbdir / "state.json"
    shot = tmp_path / "failure.png"
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            page.set_default_timeout(DEADLINE_S * 1000)
            try:
                _open_in_lab(page, url, token, "panel.ipynb")
                note_children()
                page.evaluate("window.jupyterapp.commands.execute('notebook:run-all-cells')")
                servo0 = page.locator(".umirobot-servo-0")
                servo0.wait_for(state="visible")
                wait_until(lambda: (s := read_state(state_file)) and s.get("loops", 0) > 0, "the kernel's state file")
                assert read_state(state_file)["target"] is None  # nothing sent before the slider moves

                # 1. the keyboard on the slider's handle
                handle = servo0.locator(".noUi-handle")
                handle.focus()
                for _ in range(7):
                    handle.press("ArrowRight")
                readout = servo0.locator(".widget-readout")
                wait_until(lambda: readout.inner_text().strip() not in ("", "0"), "the slider to move")
                shown = int(readout.inner_text())
                assert 0 < shown <= 90
                wait_until(lambda: (read_state(state_file) or {}).get("target") == [shown, 0, 0, 0, 0, 0],
                           f"the arm's target to follow the slider to {shown} degrees")
                wait_until(lambda: (read_state(state_file) or {}).get("servos") == [shown, 0, 0, 0, 0, 0],
                           "the simulated servo to slew there in real time")

                # 2. typing a value into the slider's readout
                readout.click()
                page.keyboard.press("Control+A")
                page.keyboard.type("-25")
                page.keyboard.press("Enter")
                wait_until(lambda: (read_state(state_file) or {}).get("target") == [-25, 0, 0, 0, 0, 0],
                           "the arm's target to follow the typed -25 degrees")
                wait_until(lambda: (read_state(state_file) or {}).get("servos") == [-25, 0, 0, 0, 0, 0],
                           "the simulated servo to reach -25 degrees")
                # the panel's refresh thread updates the page from the kernel
                page.locator(".umirobot-control-panel", has_text="servos [deg]: -25").wait_for()

                # 3. a task-space jog button runs the QP controller in the kernel
                page.locator(".umirobot-jog-x-minus").click()
                page.locator(".umirobot-status", has_text="jog -x: moved").wait_for()
                jogged = wait_until(lambda: (t := (read_state(state_file) or {}).get("target")) != [-25, 0, 0, 0, 0, 0]
                                    and t, "the jog to send a new target")
                assert jogged[5] == 0 and any(jogged[1:5])  # the gripper stays; the arm reconfigures
                wait_until(lambda: (read_state(state_file) or {}).get("servos") == jogged, "the arm to reach the jog")

                # 4. the emergency stop disables the sliders; releasing enables them again
                page.locator(".umirobot-estop").click()
                page.locator(".umirobot-status", has_text="EMERGENCY STOP: commands frozen").wait_for()
                page.locator(".umirobot-servo-0 .widget-readout[contenteditable='false']").wait_for()
                assert read_state(state_file)["target"] == jogged  # held where it was: already there
                page.locator(".umirobot-estop").click()
                page.locator(".umirobot-servo-0 .widget-readout[contenteditable='true']").wait_for()
                readout.click()
                page.keyboard.press("Control+A")
                page.keyboard.type("-25")
                page.keyboard.press("Enter")
                wait_until(lambda: (read_state(state_file) or {}).get("target", [None])[0] == -25,
                           "the released slider to send again")

                # 5. a cell run in the page prints the target
                page.evaluate(
                    """() => { const nb = window.jupyterapp.shell.currentWidget;
                               nb.content.activeCellIndex = 2;
                               return window.jupyterapp.commands.execute('notebook:run-cell'); }"""
                )
                final = read_state(state_file)["target"]
                assert final == [-25, *jogged[1:]]
                page.locator(".jp-OutputArea-output", has_text=f"TARGET {final}").wait_for()
                page.screenshot(path=str(tmp_path / "panel.png"))  # kept with pytest's temp files, to look at
            except Exception as exc:
                page.screenshot(path=str(shot))
                raise AssertionError(f"the browser test failed ({exc}); screenshot of the page: {shot}") from exc
        finally:
            browser.close()


def test_the_launcher_starts_jupyterlab_on_the_course_workspace(tmp_path):
    """``umirobot-edu lab`` for real: as root (CI) it must pass --allow-root; the workspace has no news pop-up."""
    ws, port, token = tmp_path / "ws", free_port(), secrets.token_hex(16)
    env = dict(os.environ)
    env.update({
        "JUPYTER_CONFIG_DIR": str(tmp_path / "config"), "JUPYTER_DATA_DIR": str(tmp_path / "data"),
        "JUPYTER_RUNTIME_DIR": str(tmp_path / "runtime"),
        "JUPYTERLAB_WORKSPACES_DIR": str(tmp_path / "lab-workspaces"),
    })
    log = tmp_path / "launcher.log"
    with open(log, "wb") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "umirobot_edu", "lab", "--workspace", str(ws), "--no-browser",
             "--ServerApp.ip=127.0.0.1", f"--ServerApp.port={port}", "--ServerApp.port_retries=0",
             f"--IdentityProvider.token={token}", "--LabApp.news_url=",
             "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate"],
            cwd=tmp_path, env=env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True,
        )
    url = f"http://127.0.0.1:{port}"

    def get(path: str):
        try:
            with urllib.request.urlopen(f"{url}{path}{'&' if '?' in path else '?'}token={token}", timeout=5) as r:
                return json.loads(r.read())
        except OSError:
            return None

    try:
        wait_until(lambda: get("/api/status"), "the launcher's JupyterLab to answer", proc=proc, log=log)
        if hasattr(os, "geteuid") and os.geteuid() == 0:
            assert "--allow-root" in log.read_text(), log.read_text()[-2000:]
        assert get("/api/contents/index.ipynb?content=0")["type"] == "notebook"
        settings = get("/lab/api/settings/@jupyterlab/apputils-extension:notification")
        assert settings["settings"]["fetchNews"] == "false", settings
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGTERM)
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait(timeout=10)


# -- the course index, opened and autosaved in JupyterLab, still receives the course's updates --------
INDEX_DEADLINE_S = 60.0  # bounds a hang only; the test waits for conditions
UPDATED_TITLE = "Welcome and the kit, updated mid-term"


def _metadata(path: Path):
    try:
        return json.loads(path.read_text(encoding="utf-8"))["metadata"]
    except (OSError, ValueError, KeyError):
        return None  # being replaced by the server's save: read again


@pytest.fixture
def lab_on_workspace(tmp_path):
    """The synced course workspace with JupyterLab on it (the launcher's command); yields (url, token, workspace)."""
    require_tool(Path(CHROMIUM).exists(), f"Debian's Chromium ({CHROMIUM})", "apt-get install -y chromium")
    for module in ("playwright", "psutil"):  # psutil: to stop the kernel JupyterLab starts
        require_tool(importlib.util.find_spec(module) is not None, f"Python {module}", f"pip install {module}")
    import psutil
    ws = tmp_path / "ws"
    course.sync_workspace(ws)
    course.lab_settings(ws)
    # a short autosave interval for this workspace only (a file there is kept, as a student's own setting is)
    autosave = ws / course.LAB_SETTINGS_DIR / "@jupyterlab" / "docmanager-extension" / "plugin.jupyterlab-settings"
    autosave.parent.mkdir(parents=True, exist_ok=True)
    autosave.write_text(json.dumps({"autosaveInterval": 1}))
    port, token = free_port(), secrets.token_hex(16)
    env = dict(os.environ)
    env.update({
        "JUPYTER_CONFIG_DIR": str(tmp_path / "config"), "JUPYTER_DATA_DIR": str(tmp_path / "data"),
        "JUPYTER_RUNTIME_DIR": str(tmp_path / "runtime"), "JUPYTERLAB_WORKSPACES_DIR": str(tmp_path / "lab-ws"),
    })
    cmd = course.lab_command(ws, open_browser=False, extra=[
        "--ServerApp.ip=127.0.0.1", f"--ServerApp.port={port}", "--ServerApp.port_retries=0",
        f"--IdentityProvider.token={token}", "--LabApp.news_url=",
        "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate", "--ServerApp.terminals_enabled=False",
        "--LabApp.expose_app_in_browser=True"])  # window.jupyterapp: the test asks the page about its kernel
    log = tmp_path / "jupyterlab.log"
    with open(log, "wb") as out:
        proc = subprocess.Popen(cmd, cwd=ws, env=env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
    url = f"http://127.0.0.1:{port}"
    server = psutil.Process(proc.pid)
    seen = set()

    def up():
        try:
            seen.update(server.children(recursive=True))
            with urllib.request.urlopen(f"{url}/api/status?token={token}", timeout=5) as r:
                return r.status == 200
        except (OSError, psutil.Error):
            return False

    try:
        wait_until(up, "JupyterLab to answer", timeout=INDEX_DEADLINE_S, proc=proc, log=log)
        yield url, token, ws, lambda: seen.update(server.children(recursive=True))
    finally:
        try:
            seen.update(server.children(recursive=True))  # the kernel
        except psutil.Error:
            pass
        _stop_lab(proc, seen, lambda: os.killpg(proc.pid, signal.SIGTERM))


def test_an_index_opened_and_autosaved_in_jupyterlab_still_updates(lab_on_workspace, tmp_path, monkeypatch):
    """End to end: the course index opened in JupyterLab (and autosaved there) still receives the course's updates.

    The workspace is synced from the real course, JupyterLab is started on it
    with the launcher's own command line (:func:`umirobot_edu.course.launcher.lab_command`)
    and the index is opened in Debian's Chromium driven by Playwright. The index
    names the course's kernel, so JupyterLab starts it without asking "Select
    Kernel"; the kernel's ``language_info`` then changes the notebook's metadata and
    JupyterLab autosaves it (the workspace's autosave interval is set to 1 s, so
    the test waits for that save, polling the file, instead of JupyterLab's 120 s).
    The course then changes its index (a lecture renamed), the workspace is synced
    again, and the new index is in the file and, reloaded, in the page.
    """
    from playwright.sync_api import sync_playwright  # checked by the fixture
    url, token, ws, note_children = lab_on_workspace
    index = ws / course.INDEX
    installed = _metadata(index)
    assert installed["kernelspec"] == course.COURSE_KERNELSPEC
    shot = tmp_path / "failure.png"
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS, headless=True)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 1000})
            page.set_default_timeout(INDEX_DEADLINE_S * 1000)
            try:
                _open_in_lab(page, url, token, course.INDEX)  # the course's kernel starts by itself: no "Select Kernel"
                note_children()
                assert page.locator(".jp-Dialog").count() == 0, page.locator(".jp-Dialog").inner_text()
                page.locator(".jp-RenderedMarkdown", has_text="Welcome and the kit").first.wait_for()
                # JupyterLab saves the kernel's language_info into the index: a metadata-only change
                saved = wait_until(lambda: (m := _metadata(index)) is not None and m != installed and m,
                                   "JupyterLab to autosave the index", timeout=INDEX_DEADLINE_S)
                assert "version" in saved.get("language_info", {}), saved
                page.close()  # the student closes JupyterLab; the course is updated; the launcher runs again

                lectures = [(n, s, UPDATED_TITLE if n == 1 else t, g) for n, s, t, g in course.LECTURES]
                monkeypatch.setattr(course, "LECTURES", lectures)
                report = course.sync_workspace(ws)
                assert course.INDEX in report.updated, report.summary()
                assert f"kept (yours): {course.INDEX}" not in report.summary()
                assert UPDATED_TITLE in "".join(nbformat.read(index, as_version=4).cells[0].source)

                page = browser.new_page(viewport={"width": 1400, "height": 1000})
                page.set_default_timeout(INDEX_DEADLINE_S * 1000)
                page.goto(f"{url}/lab/tree/{course.INDEX}?token={token}")
                page.locator(".jp-RenderedMarkdown", has_text=UPDATED_TITLE).first.wait_for()
            except Exception as exc:
                page.screenshot(path=str(shot))
                raise AssertionError(f"the browser test failed ({exc}); screenshot of the page: {shot}") from exc
        finally:
            browser.close()
