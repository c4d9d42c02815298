"""Helpers the hub tests share: running code in a user's kernel through the hub, and driving JupyterLab
in a real browser as a student does (menus, keyboard and clicks only: a hub's JupyterLab does not expose
its application object to the page, so no ``window.jupyterapp``)."""
import importlib.util
import io
import json
import re
import socket
import sys
import time
from pathlib import Path

from test_lab_e2e import CHROMIUM_ARGS  # noqa: F401  (the flags measured to work here, in one place)

ROOT = Path(__file__).resolve().parents[1]

VIEW = ".umirobot-widget-view"


def bench(name: str = "bench_hub_load"):
    """``benchmarks/NAME.py`` as a module: by default the one hub-over-HTTP client (login, kernels) here;
    ``bench_hub_service`` serves the quiz service in a thread (``serve_in_thread``)."""
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


def free_port() -> int:
    """A TCP port free on loopback now (for the hub's own)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def stop_demo(proc, state: Path, timeout_s: float) -> str:
    """Ctrl-C the demo launcher ``proc`` (stdout piped, text) and return the rest of its output.

    If it has not exited after ``timeout_s``: its threads' stacks (SIGUSR1: the launcher's faulthandler), the
    processes of its tree and the hub log's tail are gathered, every process of the tree is killed (the hub
    runs in a session of its own: killing the launcher alone leaves it running), and AssertionError says all.
    """
    import signal
    import subprocess

    from umirobot_edu.instructor.hub import processes

    tree = processes.descendants(proc.pid)
    proc.send_signal(signal.SIGINT)
    try:
        return proc.communicate(timeout=timeout_s)[0]
    except subprocess.TimeoutExpired:
        pass
    proc.send_signal(signal.SIGUSR1)
    try:
        out = proc.communicate(timeout=5)[0]
    except subprocess.TimeoutExpired as exc:
        out = exc.output.decode("utf-8", "replace") if isinstance(exc.output, bytes) else (exc.output or "")
    tree.update(processes.descendants(proc.pid))
    listing = []
    for pid in processes.alive(tree):
        try:
            stat = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode("utf-8", "replace")
            wchan = Path(f"/proc/{pid}/wchan").read_text()
        except OSError:
            continue
        listing.append(f"  {pid} {stat} wchan={wchan} {cmd[:160]}")
    processes.kill_all(tree)
    proc.kill()
    proc.wait(10)
    log = state / "jupyterhub.log"
    raise AssertionError(
        f"the demo launcher did not stop within {timeout_s:.0f} s of Ctrl-C; everything of it is killed now.\n"
        f"its output (and stacks):\n{out[-6000:]}\nits processes then:\n" + "\n".join(listing)
        + "\nthe hub log's end:\n" + (log.read_text()[-4000:] if log.exists() else "(none)"))


def login(hub, user: str):
    """``user`` logged in with the hub's login form: ``(requests session, new API token)``."""
    return bench().login(hub["url"], user, hub["password"], note="test")


def start_servers(hub, users, timeout_s: float = 120.0, already_running_ok: bool = True) -> dict[str, float]:
    """Start ``users``' servers at once through the REST API and wait until each is ready.

    Returns each one's start time in seconds; fails with the hub's log when one is not ready in
    ``timeout_s``. A server already running (400) counts as started, unless ``already_running_ok`` is False.
    """
    import requests

    def api(user, method, path):
        return requests.request(method, f"{hub['url']}{path}", timeout=30,
                                headers={"Authorization": f"token {hub['tokens'][user]}"})

    started, took = {}, {}
    for user in users:  # every spawn first, so they run at once
        started[user] = time.monotonic()
        reply = api(user, "POST", f"/hub/api/users/{user}/server")
        allowed = (201, 202, 400) if already_running_ok else (201, 202)
        assert reply.status_code in allowed, f"starting {user}'s server: {reply.status_code} {reply.text}"
    deadline = time.monotonic() + timeout_s
    while len(took) < len(started) and time.monotonic() < deadline:
        for user in sorted(set(started) - set(took)):
            if api(user, "GET", f"/hub/api/users/{user}").json().get("servers", {}).get("", {}).get("ready"):
                took[user] = time.monotonic() - started[user]
        time.sleep(0.3)
    assert len(took) == len(started), (f"servers not ready in {timeout_s} s: {set(started) - set(took)}\n"
                                       + (hub["state"] / "jupyterhub.log").read_text()[-4000:])
    return took


def run_code(hub, user: str, code: str) -> str:
    """Run ``code`` in a new kernel of ``user``'s server (kernels REST API and its WebSocket); its stdout."""
    kernel = bench().KernelSession(hub["url"], hub["port"], user, hub["tokens"][user], timeout_s=90)
    try:
        return kernel.execute(code, timeout_s=90)
    finally:
        kernel.close()


#: what listens on TCP in the caller's sandbox, and which processes run there (for "no meshcat server")
LISTENERS_PROBE = r"""
import glob, json, os, pathlib
from jupyter_core.paths import jupyter_runtime_dir
owner, cmdlines = {}, {}
for d in pathlib.Path('/proc').iterdir():
    if not d.name.isdigit():
        continue
    try:
        cmdlines[d.name] = (d / 'cmdline').read_bytes().replace(b'\0', b' ').decode().strip()
        for fd in (d / 'fd').iterdir():
            link = os.readlink(fd)
            if link.startswith('socket:['):
                owner[link[8:-1]] = d.name
    except OSError:
        pass
listening = []
for table in ('/proc/net/tcp', '/proc/net/tcp6'):  # the host's network: keep only our own sockets' inodes
    for line in pathlib.Path(table).read_text().splitlines()[1:]:
        f = line.split()
        if f[3] == '0A' and f[9] in owner:
            listening.append([int(f[1].rsplit(':', 1)[1], 16), cmdlines.get(owner[f[9]], '')])
kernels = []  # each running kernel's connection file: how its server reaches it
for path in glob.glob(os.path.join(jupyter_runtime_dir(), 'kernel-*.json')):
    info = json.loads(pathlib.Path(path).read_text())
    kernels.append({'file': path, 'transport': info['transport'], 'ip': info['ip'],
                    'ports': sorted(v for k, v in info.items() if k.endswith('_port'))})
print(json.dumps({'listening': listening, 'kernels': kernels,
                  'server_url': os.environ.get('JUPYTERHUB_SERVICE_URL', ''),
                  'processes': sorted(cmdlines.values())}))
"""


# -- JupyterLab in the browser -------------------------------------------------------------------------
def browser_login(browser, hub, user: str, timeout_s: float):
    """A new browser context (its own cookies) logged in as ``user`` through the hub's login form."""
    page = browser.new_context(viewport={"width": 1280, "height": 900}).new_page()
    page.set_default_timeout(timeout_s * 1000)
    page.goto(f"{hub['url']}/hub/login")
    page.fill("input[name=username]", user)
    page.fill("input[name=password]", hub["password"])
    page.click("#login_submit, input[type=submit], button[type=submit]")
    page.wait_for_url(re.compile(rf".*/user/{user}/lab.*"), timeout=timeout_s * 1000)
    return page


#: the notebook panel the student sees (other tabs are hidden with CSS content-visibility, not removed)
_CURRENT_PANEL_JS = """() => {
  const shown = [...document.querySelectorAll('.jp-NotebookPanel')].filter(p =>
      !p.classList.contains('lm-mod-hidden') && getComputedStyle(p).contentVisibility !== 'hidden'
      && p.offsetWidth > 0);
  return shown.length === 1 ? shown[0].id : null;
}"""


def open_notebook(page, hub, user: str, path: str, navigate: bool = True):
    """Open ``path`` (relative to the workspace) in JupyterLab; the locator of its notebook panel.

    ``navigate``: load JupyterLab at the notebook's URL; else, in the JupyterLab already shown, with
    File > Open from Path (leaving a page with unsaved notebooks would stop at the browser's prompt).
    """
    stem = path.rsplit("/", 1)[-1].removesuffix(".ipynb")
    if navigate:
        page.goto(f"{hub['url']}/user/{user}/lab/tree/{path}")
    else:
        menu(page, "File", "Open from Path", exact=False)
        field = page.locator(".jp-Dialog input").first
        field.fill(path)
        field.press("Enter")
    page.wait_for_selector(f"li.lm-TabBar-tab.lm-mod-current[title*='{stem}']")
    page.wait_for_selector(".jp-NotebookPanel .jp-Cell", state="attached")
    page.wait_for_timeout(1000)  # a restored tab asks for its kernel about now
    activate(page, stem)
    panel_id = page.wait_for_function(_CURRENT_PANEL_JS).json_value()
    return page.locator(f"[id='{panel_id}']")


def settle_dialogs(page, keep: str = "") -> None:
    """Answer what JupyterLab may put over the page: a "Select Kernel" dialog (no kernel for the course
    index that login restores, unless it is ``keep``; the default kernel otherwise), the news toast (no)."""
    for _ in range(3):
        dialog = page.locator(".jp-Dialog")
        if not dialog.count() or not dialog.first.is_visible():
            break
        text = dialog.first.inner_text()
        other = "Select Kernel" in text and not (keep and keep in text) and '"index.ipynb"' in text
        answer = ".jp-mod-reject" if other else ".jp-mod-accept"
        page.locator(f".jp-Dialog {answer}").first.click()
        page.wait_for_timeout(300)
    news = page.locator(".Toastify__toast", has_text="Jupyter news").locator("button", has_text=re.compile("^No$"))
    if news.count():
        try:  # a toast slides in and out: never wait on it
            news.first.click(timeout=2000)
        except Exception:  # noqa: BLE001 - it went away by itself
            pass


def no_news(hub, user: str) -> None:
    """Turn off JupyterLab's "official Jupyter news?" toast for ``user`` (their settings, through the API)."""
    import requests

    reply = requests.put(f"{hub['url']}/user/{user}/lab/api/settings/@jupyterlab/apputils-extension:notification",
                         json={"raw": json.dumps({"fetchNews": "false", "checkForUpdates": False})},
                         headers={"Authorization": f"token {hub['tokens'][user]}"}, timeout=30)
    assert reply.status_code == 204, reply.text


def activate(page, stem: str) -> None:
    """Make notebook ``stem`` JupyterLab's current document (its tab clicked), as the menus act on that one."""
    settle_dialogs(page, stem)
    page.locator(f"li.lm-TabBar-tab[title*='{stem}']").first.click()
    page.locator(".jp-StatusBar-Widget", has_text=f"{stem}.ipynb").first.wait_for()


def menu(page, top: str, item: str, exact: bool = True) -> None:
    """Click ``top`` in JupyterLab's menu bar, then ``item`` in its menu (exact labels, or a prefix)."""
    settle_dialogs(page)
    page.locator(".lm-MenuBar-itemLabel", has_text=re.compile(rf"^{re.escape(top)}$")).click()
    label = re.compile(rf"^{re.escape(item)}" + ("$" if exact else ""))
    page.locator(".lm-Menu-itemLabel", has_text=label).click()


_PROMPTS_JS = """(id) => [...document.getElementById(id).querySelectorAll('.jp-CodeCell')].map(
    c => ((c.querySelector('.jp-InputPrompt') || {}).textContent || '').trim())"""
_ERRORS_JS = """(id) => [...document.getElementById(id).querySelectorAll(
    '.jp-OutputArea-output[data-mime-type="application/vnd.jupyter.stderr"]')].map(e => e.innerText)
    .filter(t => t.includes('Traceback') || /^\\w+(Error|Exception)\\b/m.test(t))"""


def run_state(panel) -> tuple[str, list[str]]:
    """``("done" | "running" | "stopped", error texts)`` of a notebook after Run All Cells.

    Done: every code cell has an execution number. Stopped: none runs and some never ran (a cell
    raised, and JupyterLab does not run the cells after it), or an error is shown.
    """
    panel_id = panel.get_attribute("id")
    prompts = panel.page.evaluate(_PROMPTS_JS, panel_id)
    errors = panel.page.evaluate(_ERRORS_JS, panel_id)
    numbered = [bool(re.fullmatch(r"\[\d+\]:?", p)) for p in prompts]
    if errors:
        return "stopped", errors
    if prompts and all(numbered):
        return "done", []
    if any(numbered) and not any("*" in p for p in prompts):
        return "stopped", [f"cells never ran after the last numbered one: prompts {prompts}"]
    return "running", []


def canvas(page, selector: str):
    """The pixels (H x W x 3 ints) of the first viewer canvas under ``selector``, after two frames."""
    import numpy as np
    from PIL import Image

    view = page.locator(f"{selector} {VIEW} canvas").first
    # the page in front of its browser (Chromium pauses drawing in a covered page: a second tab or a
    # dialog's page); the frame wait is bounded so it can never hang
    page.bring_to_front()
    view.scroll_into_view_if_needed()
    page.evaluate("() => new Promise(r => { requestAnimationFrame(() => requestAnimationFrame(r)); "
                  "setTimeout(r, 1000); })")
    page.wait_for_timeout(200)
    return np.asarray(Image.open(io.BytesIO(view.screenshot())).convert("RGB")).astype(int)


def robot_fraction(img) -> float:
    """Share of pixels in the hue of the arm's printed parts (viz/scene.py PRINTED, orange 0xF08A24).

    Saturated orange under any shading: red the largest channel, hue 10-50 degrees, saturation > 0.6.
    The table (0xC9A36B) is too pale, the DH frames' red and the grid are other hues.
    """
    import numpy as np

    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    hi, lo = img.max(axis=2), img.min(axis=2)
    span = np.maximum(hi - lo, 1)
    hue = 60.0 * (g - b) / span
    return float(np.mean((r == hi) & (hi > 80) & ((hi - lo) > 0.6 * hi) & (hue > 10) & (hue < 50)))


def changed_fraction(a, b) -> float:
    """Share of pixels whose colour moved by more than 40 grey levels (beyond rendering noise)."""
    import numpy as np

    if a.shape != b.shape:
        return 1.0
    return float(np.mean(np.abs(a - b).max(axis=2) > 40))


def save_image(img, path) -> None:
    """Keep a canvas (from :func:`canvas`) as a PNG, to look at after a failure."""
    import numpy as np
    from PIL import Image

    Image.fromarray(np.asarray(img, dtype=np.uint8)).save(path)
