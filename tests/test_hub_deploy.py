"""The hub deployment files without a hub: YAML and config lint, the sandbox layout, the helpers.

No cluster or registry exists here, so ``values.yaml`` is parsed and its keys
checked against the Zero to JupyterHub 4.x options this course uses, and
``jupyterhub_config.py`` is executed with a plain traitlets config for each
authenticator choice. The image's install steps themselves run in
``tests/test_hub.py`` (a fresh venv), which the demo hub then uses.
"""
from __future__ import annotations

import ast
import os
import runpy
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from umirobot_edu.course.workspace import seed_workspace
from umirobot_edu.instructor.hub import sandbox
from umirobot_edu.instructor.hub.processes import alive, descendants, kill_all

ROOT = Path(__file__).resolve().parents[1]
DEPLOY = ROOT / "deploy" / "jupyterhub"
IMAGE = DEPLOY / "image"

# The Zero to JupyterHub 4.x chart options values.yaml may use (a subset of the chart's
# values.schema.json, written out from its documentation: a typo or a moved key fails here).
LEAF = None
Z2JH_KEYS = {
    "hub": {"config": dict, "extraConfig": dict, "db": {"type": LEAF, "pvc": dict}, "resources": dict},
    "singleuser": {
        "image": {"name": LEAF, "tag": LEAF, "pullPolicy": LEAF},
        "defaultUrl": LEAF, "lifecycleHooks": {"postStart": dict, "preStop": dict},
        "cpu": {"guarantee": LEAF, "limit": LEAF}, "memory": {"guarantee": LEAF, "limit": LEAF},
        "storage": {"type": LEAF, "capacity": LEAF, "homeMountPath": LEAF},
        "networkPolicy": {"enabled": LEAF, "egressAllowRules": {
            "cloudMetadataServer": LEAF, "dnsPortsCloudMetadataServer": LEAF, "dnsPortsKubeSystemNamespace": LEAF,
            "dnsPortsPrivateIPs": LEAF, "nonPrivateIPs": LEAF, "privateIPs": LEAF}},
        "extraEnv": dict, "cmd": LEAF,
    },
    "proxy": {"https": {"enabled": LEAF, "hosts": LEAF, "type": LEAF,
                        "letsencrypt": {"contactEmail": LEAF}}, "secretToken": LEAF},
    "cull": {"enabled": LEAF, "timeout": LEAF, "every": LEAF, "users": LEAF, "maxAge": LEAF},
    "scheduling": {"userScheduler": {"enabled": LEAF}, "podPriority": {"enabled": LEAF},
                   "userPlaceholder": {"enabled": LEAF, "replicas": LEAF}},
    "prePuller": {"hook": {"enabled": LEAF}, "continuous": {"enabled": LEAF}},
}


def _unknown_keys(values: dict, schema: dict, where: str = "") -> list[str]:
    bad = []
    for key, value in values.items():
        path = f"{where}.{key}" if where else key
        if key not in schema:
            bad.append(path)
        elif isinstance(schema[key], dict):
            if not isinstance(value, dict):
                bad.append(f"{path} (expected a mapping)")
            else:
                bad += _unknown_keys(value, schema[key], path)
        elif schema[key] is dict and not isinstance(value, dict):
            bad.append(f"{path} (expected a mapping)")
    return bad


def test_values_yaml_parses_and_uses_only_known_chart_keys():
    values = yaml.safe_load((DEPLOY / "values.yaml").read_text())
    assert _unknown_keys(values, Z2JH_KEYS) == []
    image = values["singleuser"]["image"]
    assert image["tag"] not in ("latest", "") and isinstance(image["tag"], str)
    assert values["singleuser"]["defaultUrl"] == "/lab/tree/umirobot-course/index.ipynb"
    assert values["hub"]["config"]["JupyterHub"]["authenticator_class"] != "dummy"
    command = values["singleuser"]["lifecycleHooks"]["postStart"]["exec"]["command"]
    assert command[:3] == ["python", "-m", "umirobot_edu.course.workspace"]
    assert command[3] == "/opt/umirobot-course"  # where the Dockerfile's postBuild writes the template


def test_dockerfile_runs_the_image_files_and_installs_no_editable_package():
    text = (IMAGE / "Dockerfile").read_text()
    for name in ("apt.txt", "requirements.txt", "postBuild"):
        assert f"deploy/jupyterhub/image/{name}" in text and (IMAGE / name).is_file()
    assert "pip install -e" not in text and "--editable" not in text
    assert os.access(IMAGE / "postBuild", os.X_OK)
    subprocess.run(["bash", "-n", str(IMAGE / "postBuild")], check=True)


def test_requirements_match_the_hub_major_version():
    from packaging.requirements import Requirement

    reqs = [Requirement(line.split("#")[0]) for line in (IMAGE / "requirements.txt").read_text().splitlines()
            if line.split("#")[0].strip()]
    hub = next(r for r in reqs if r.name == "jupyterhub")
    assert hub.specifier.contains("5.4.4") and not hub.specifier.contains("6.0.0")
    jupyterhub = pytest.importorskip("jupyterhub")
    assert hub.specifier.contains(jupyterhub.__version__), "the demo hub must run the image's major version"


def test_apt_txt_names_known_debian_packages():
    names = [line.strip() for line in (IMAGE / "apt.txt").read_text().splitlines()
             if line.strip() and not line.startswith("#")]
    assert names
    if shutil.which("apt-cache") is None:
        pytest.skip("apt-cache is not available to check the names")
    for name in names:
        assert subprocess.run(["apt-cache", "show", name], capture_output=True).returncode == 0, name


@pytest.fixture
def fake_env(tmp_path, monkeypatch):
    prefix = tmp_path / "env"
    (prefix / "bin").mkdir(parents=True)
    (prefix / "pyvenv.cfg").write_text(f"home = {Path(sys.base_prefix) / 'bin'}\n")
    monkeypatch.setenv("UMIROBOT_HUB_STATE", str(tmp_path / "state"))
    monkeypatch.setenv("UMIROBOT_HUB_ENV", str(prefix))
    return prefix


def _load_config(monkeypatch, auth: str, **env) -> object:
    from traitlets.config import Config

    monkeypatch.setenv("UMIROBOT_HUB_AUTH", auth)
    for key, value in env.items():
        monkeypatch.setenv(key, value)
    config = Config()
    runpy.run_path(str(DEPLOY / "jupyterhub_config.py"), init_globals={"get_config": lambda: config})
    return config


@pytest.mark.parametrize("auth, expected, env", [
    ("native", "native", {}),
    ("oauth", "generic-oauth", {k: "x" for k in ("OAUTH_CLIENT_ID", "OAUTH_CLIENT_SECRET", "OAUTH_CALLBACK_URL",
                                                 "OAUTH_AUTHORIZE_URL", "OAUTH_TOKEN_URL", "OAUTH_USERDATA_URL")}),
    ("lti13", "ltiauthenticator.lti13.auth.LTI13Authenticator",
     {k: "x" for k in ("LTI_ISSUER", "LTI_AUTHORIZE_URL", "LTI_JWKS_URL", "LTI_CLIENT_ID")}),
])
def test_machine_config_sets_the_sandbox_spawner_and_a_real_authenticator(fake_env, monkeypatch, auth, expected, env):
    config = _load_config(monkeypatch, auth, **env)
    assert config.JupyterHub.authenticator_class == expected
    assert config.JupyterHub.spawner_class == "umirobot_edu.instructor.hub.spawner.BubblewrapSpawner"
    assert config.BubblewrapSpawner.environment_prefix == str(fake_env)
    assert config.Spawner.cmd == [str(fake_env / "bin" / "jupyterhub-singleuser")]
    assert config.JupyterHub.bind_url.startswith("http://127.0.0.1:")
    assert config.JupyterHub.cleanup_servers is True and config.JupyterHub.cleanup_proxy is True


def test_machine_config_refuses_the_dummy_authenticator(fake_env, monkeypatch):
    with pytest.raises(SystemExit, match="native, oauth or lti13"):
        _load_config(monkeypatch, "dummy")


def test_bwrap_layout_shows_only_the_users_own_home_and_shares_the_network(tmp_path):
    layout = sandbox.Layout(name="alice", uid=200001, host_home=tmp_path / "homes" / "alice",
                            etc_dir=tmp_path / "etc" / "alice", read_only=[sys.base_prefix, str(tmp_path / "env")])
    (tmp_path / "env").mkdir()
    for as_root in (False, True):
        args = sandbox.bwrap_args(layout, as_root)
        assert "--unshare-all" in args and "--share-net" in args and "--die-with-parent" in args
        binds = [args[i + 1:i + 3] for i, a in enumerate(args) if a in ("--bind", "--ro-bind")]
        writable = [b for i, b in enumerate(binds) if args[args.index(b[0]) - 1] == "--bind"]
        assert writable == [[str(tmp_path / "homes" / "alice"), "/home/alice"]]
        assert not any(str(ROOT) == src or src.startswith(str(ROOT) + "/") for src, _ in binds)
        tmpfs = [args[i - 4:i + 2] for i, a in enumerate(args) if a == "--tmpfs"]
        assert tmpfs == [["--perms", "01777", "--size", str(layout.tmp_bytes), "--tmpfs", "/tmp"],
                         ["--perms", "01777", "--size", str(layout.tmp_bytes), "--tmpfs", "/dev/shm"]]
        assert args.index("/tmp") < args.index(str(tmp_path / "env"))  # binds below /tmp stay visible
        assert ("--uid" in args) is (not as_root)
    assert sandbox.drop_privileges(200001, ["x"])[:2] == ["/usr/bin/setpriv", "--reuid=200001"]
    assert sandbox.uid_map(200001) == "0 0 1\n200001 200001 1\n"


def test_home_names_are_plain_or_hashed():
    assert sandbox.home_name("alice") == "alice"
    for odd in ("../bob", "Bob", "a b", ".", "x" * 80, "al/ice"):
        name = sandbox.home_name(odd)
        assert name.startswith("u-") and "/" not in name and len(name) == 18


def test_seeding_a_workspace_never_overwrites_a_students_file(tmp_path):
    template = tmp_path / "template"
    (template / "lectures").mkdir(parents=True)
    (template / "index.ipynb").write_text("index")
    (template / "lectures" / "08.ipynb").write_text("course")
    workspace = tmp_path / "ws"
    assert sorted(seed_workspace(template, workspace)) == ["index.ipynb", "lectures/08.ipynb"]
    (workspace / "lectures" / "08.ipynb").write_text("mine")
    (workspace / "index.ipynb").unlink()
    assert seed_workspace(template, workspace) == ["index.ipynb"]
    assert (workspace / "lectures" / "08.ipynb").read_text() == "mine"
    with pytest.raises(FileNotFoundError, match="no index.ipynb"):
        seed_workspace(tmp_path / "nothing", workspace)


def test_the_users_uid_base_is_set_per_hub_and_a_bad_one_is_refused(fake_env, monkeypatch):
    """Two hubs on one machine: each its own UMIROBOT_HUB_UID_BASE, so no user of one has a uid of the other."""
    from umirobot_edu.instructor.hub.spawner import BubblewrapSpawner

    monkeypatch.delenv("UMIROBOT_HUB_UID_BASE", raising=False)
    assert _load_config(monkeypatch, "native").BubblewrapSpawner.uid_base == 200000
    config = _load_config(monkeypatch, "native", UMIROBOT_HUB_UID_BASE="300000")
    assert config.BubblewrapSpawner.uid_base == 300000
    spawner = BubblewrapSpawner(config=config)
    spawner.user = type("User", (), {"id": 7, "name": "alice"})()
    assert spawner.sandbox_uid == 300007
    for bad in ("-5", "99999", "2e5", "4294967295", "lots"):
        with pytest.raises(ValueError, match="UMIROBOT_HUB_UID_BASE must be a whole number from 100000"):
            _load_config(monkeypatch, "native", UMIROBOT_HUB_UID_BASE=bad)


def test_the_demo_refuses_a_bad_uid_base_before_it_builds_anything(monkeypatch, tmp_path):
    from umirobot_edu.instructor.hub import demo

    monkeypatch.setattr(demo, "problems", lambda: [])
    monkeypatch.setattr(demo, "build_environment", lambda *a, **k: pytest.fail("built an environment"))
    monkeypatch.setenv("UMIROBOT_HUB_UID_BASE", "12")
    with pytest.raises(demo.DemoError, match="UMIROBOT_HUB_UID_BASE must be a whole number .* got '12'"):
        demo.start_demo(8000, state_dir=tmp_path / "state")
    assert not (tmp_path / "state").exists()


def test_a_saved_pid_that_now_names_another_process_is_never_signalled(monkeypatch):
    """A hub restarted after it died (kill -9, a reboot): its servers died with it (bwrap --die-with-parent),
    and the pids in its database may be other processes' by now. The hub must not signal them as servers."""
    import asyncio

    from umirobot_edu.instructor.hub.spawner import BubblewrapSpawner

    other = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])  # a stranger now at that pid
    try:
        def spawner():
            made = BubblewrapSpawner()
            made.user = type("User", (), {"id": 1, "name": "alice"})()
            return made

        before = spawner()
        before.pid, before.init_pid = other.pid, other.pid
        saved = before.get_state()
        assert saved["pid"] == saved["init_pid"] == other.pid and saved["pid_start"] == saved["init_start"]
        signals = []
        monkeypatch.setattr(os, "kill", lambda pid, sig: signals.append((pid, sig)))
        for state in ({**saved, "pid_start": saved["pid_start"] + 1, "init_start": saved["init_start"] + 1},
                      {"pid": other.pid, "init_pid": other.pid}):  # another process; or saved before the starts were
            after = spawner()
            after.load_state(state)
            assert (after.pid, after.init_pid) == (0, 0)
            assert asyncio.run(after.poll()) == 0  # stopped: JupyterHub then stops nothing
            asyncio.run(after.stop())
        assert signals == [], f"signalled a process that is not the server: {signals}"
        same = spawner()
        same.load_state(saved)  # the very process (a hub that did not restart): kept
        assert (same.pid, same.init_pid) == (other.pid, other.pid)
    finally:
        monkeypatch.undo()
        other.kill()
        other.wait()


def test_a_launcher_that_ignores_ctrl_c_fails_with_its_stacks_and_leaves_nothing(tmp_path):
    """The hub tests' stop (hub_support.stop_demo): a hung launcher is diagnosed, and its whole tree killed."""
    import hub_support

    hung = subprocess.Popen([sys.executable, "-c",
                             "import faulthandler, signal, subprocess, sys, time\n"
                             "faulthandler.register(signal.SIGUSR1, all_threads=True)\n"
                             "signal.signal(signal.SIGINT, signal.SIG_IGN)\n"
                             "subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(120)'],"
                             " start_new_session=True)\n"  # the hub: a session of its own
                             "print('up', flush=True)\n"
                             "def stuck_here(): time.sleep(120)\n"
                             "stuck_here()\n"],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    assert hung.stdout.readline() == "up\n"
    deadline = time.monotonic() + 10
    while not descendants(hung.pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    tree = descendants(hung.pid)
    (tmp_path / "jupyterhub.log").write_text("the hub's last words\n")
    with pytest.raises(AssertionError) as failed:
        hub_support.stop_demo(hung, tmp_path, 1)
    text = str(failed.value)
    assert "did not stop within 1 s" in text and "stuck_here" in text and "the hub's last words" in text
    assert alive(tree) == [] and hung.poll() is not None


DEMO_WITH_A_STAND_IN_HUB = """
import subprocess, sys
from pathlib import Path
from umirobot_edu.instructor.hub import demo
state = Path(sys.argv[1])
def start_demo(*args, **kwargs):  # the hub: a process of its own session that SIGINT ends (unless ignored)
    hub = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(120)"], start_new_session=True)
    return demo.DemoHub(hub, "http://127.0.0.1:1", ("alice",), "pw", "apw", state, state / "jupyterhub.log")
demo.start_demo = start_demo
sys.exit(demo.run_demo(8000, ("alice",), None, state, None))
"""


def test_ctrl_c_stops_a_demo_started_with_sigint_ignored(tmp_path):
    """A demo started as a background job of a script ('&' without job control) inherits SIGINT ignored;
    Python keeps it so, and Ctrl-C (or kill -INT) never reached the launcher: the hub ran on."""
    import signal

    launcher = subprocess.Popen([sys.executable, "-c", DEMO_WITH_A_STAND_IN_HUB, str(tmp_path)], cwd=ROOT,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    try:
        lines = []
        while not any("Ctrl-C stops the hub" in line for line in lines):
            line = launcher.stdout.readline()
            assert line, "".join(lines)
            lines.append(line)
        hub = descendants(launcher.pid)
        launcher.send_signal(signal.SIGINT)
        out = launcher.communicate(timeout=20)[0]  # the demo's own stop waits 30 s for a hub ignoring SIGINT
        assert launcher.returncode == 0 and "hub: stopping" in out and "no process left" in out, out
        assert alive(hub) == []
    finally:
        launcher.kill()
        launcher.wait()


def test_process_tree_is_found_and_killed():
    parent = subprocess.Popen([sys.executable, "-c",
                               "import subprocess, sys, time\n"
                               "subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)'])\n"
                               "time.sleep(60)\n"])
    try:
        # the parent's own tree: pytest may have other children (a zombie of an earlier test is not running)
        deadline = time.monotonic() + 10
        while not descendants(parent.pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        tree = {pid: start for pid, start in descendants(os.getpid()).items()
                if pid == parent.pid or pid in descendants(parent.pid)}
        assert parent.pid in tree and len(tree) == 2
        assert sorted(kill_all(tree)) == sorted(tree)  # both were running, both killed
        parent.wait(5)
        assert alive(tree) == []
    finally:
        parent.kill()


def test_hub_modules_import_no_robot_package():
    robot = ("maths", "control", "arms", "teleop", "viz", "ui")
    for path in (ROOT / "umirobot_edu" / "course" / "hub").glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                module = node.module or ""
                names = [module if node.level == 0 else "umirobot_edu.instructor.hub." + module]
                if node.level >= 3:
                    names = ["umirobot_edu." + module]
            for name in names:
                parts = name.split(".")
                assert not (parts[0] == "umirobot_edu" and len(parts) > 1 and parts[1] in robot), (path, name)
                assert parts[0] != "ipywidgets", (path, name)


# -- the demo's first start: configurable-http-proxy, and the state it keeps --------------------------
def _fake_npm(folder: Path) -> Path:
    """An ``npm`` that records its arguments and installs a stand-in proxy where npm would (``--prefix``)."""
    npm = folder / "npm"
    npm.write_text("#!/bin/sh\necho \"$@\" >> \"$(dirname \"$0\")/npm.args\"\n"
                   "while [ \"$1\" != --prefix ]; do shift; done\n"
                   "mkdir -p \"$2/node_modules/.bin\" && printf '#!/bin/sh\\n' > \"$2/node_modules/.bin/"
                   "configurable-http-proxy\" && chmod +x \"$2/node_modules/.bin/configurable-http-proxy\"\n")
    npm.chmod(0o755)
    return npm


def test_the_hubs_first_start_installs_the_proxy_with_npm_and_says_so(tmp_path, monkeypatch):
    from umirobot_edu.instructor.hub import demo

    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    _fake_npm(bin_dir)
    monkeypatch.setenv("PATH", f"{bin_dir}{os.pathsep}/usr/bin:/bin")
    said: list[str] = []
    prefix = tmp_path / "venv"
    found = demo.install_proxy(prefix, log=said.append)
    assert found == str(prefix / "node_modules" / ".bin" / "configurable-http-proxy")
    args = (bin_dir / "npm.args").read_text().split()
    assert args[:3] == ["install", "--prefix", str(prefix)] and args[-1] == demo.PROXY_PACKAGE
    assert "installing configurable-http-proxy@5" in said[0] and "first start only" in said[0]
    said.clear()
    assert demo.install_proxy(prefix, log=said.append) == found and not said  # installed: npm not run again
    assert len((bin_dir / "npm.args").read_text().splitlines()) == 1


def test_without_npm_the_hub_says_what_to_install(tmp_path, monkeypatch):
    from umirobot_edu.instructor.hub import demo

    monkeypatch.setenv("PATH", str(tmp_path))  # no npm, no proxy on PATH
    with pytest.raises(demo.DemoError) as err:
        demo.install_proxy(tmp_path / "venv", log=lambda line: None)
    assert "npm (Node.js)" in str(err.value) and "apt-get install nodejs npm" in str(err.value)
    monkeypatch.setattr(demo, "proxy_search_dirs", lambda: [tmp_path / "none"])
    assert any("Node.js" in p for p in demo.problems())


def test_the_demos_state_is_kept_and_fresh_moves_it_aside_never_deleting(tmp_path, monkeypatch):
    from umirobot_edu.instructor.hub import demo

    monkeypatch.setenv("UMIROBOT_CACHE", str(tmp_path / "cache"))
    assert demo.default_state_dir() == tmp_path / "cache" / "hub-demo"
    state = tmp_path / "state"
    upload = state / "quiz-service" / "submissions" / "01_servo_maths" / "alice" / "0001.ipynb"
    upload.parent.mkdir(parents=True)
    upload.write_text("{}")
    (state / "quiz-service" / "server.key").write_text("key")
    said: list[str] = []
    aside = demo.fresh_state(state, log=said.append)
    assert not state.exists() and (aside / upload.relative_to(state)).read_text() == "{}"
    assert (aside / "quiz-service" / "server.key").read_text() == "key" and str(aside) in said[0]
    assert demo.fresh_state(state, log=said.append) is None  # nothing there: nothing moved
    state.mkdir()
    (state / "jupyterhub.pid").write_text(str(os.getpid()))  # a live process holds it
    with pytest.raises(demo.DemoError, match="still runs on the state folder"):
        demo.check_state_free(state)
    (state / "jupyterhub.pid").write_text("999999999")
    demo.check_state_free(state)  # a stale pid file: free


def test_every_file_the_deploy_page_names_is_where_its_steps_use_it():
    """docs/deploy.md's deploy/ files exist; those its Kubernetes steps use after ``cd EDITION`` ship in the
    edition (the one-machine steps run jupyterhub_config.py from the instructor's checkout:
    ``test_hub_service.py::test_one_machine_steps_as_written`` runs them)."""
    import re

    from umirobot_edu.instructor.release.content import FILES, TREES

    text = (ROOT / "docs" / "deploy.md").read_text()
    named = {p.rstrip("/.") for p in re.findall(r"deploy/jupyterhub/[\w./-]*", text)}
    assert named and not [p for p in named if not (ROOT / p).exists()], named
    kubernetes = text[text.index("## Kubernetes"):text.index("## How students log in")]
    in_edition = {p.rstrip("/.") for p in re.findall(r"deploy/jupyterhub/[\w./-]*", kubernetes)}
    shipped = [p for p in in_edition if p in FILES or any(p == t or p.startswith(t + "/") for t in TREES)]
    assert sorted(shipped) == sorted(in_edition), f"named in the Kubernetes steps, not in the edition: " \
                                                  f"{sorted(in_edition - set(shipped))}"
    one_machine = text[text.index("## One machine, for a class"):text.index("## Kubernetes")]
    assert "/srv/umirobot-hub/course/deploy/jupyterhub/jupyterhub_config.py" in one_machine
