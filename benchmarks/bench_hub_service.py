"""Is the ``umirobot-quiz`` hub service fair? Another student's latency while one student floods it.

Run: ``python benchmarks/bench_hub_service.py [--rounds 3] [--attempts 600] [--uploads 12] [--before REV]``

Two versions of the service run side by side, each in its own process on
loopback, with the course's real quizzes and assignments and a stand-in for
the hub's token check (:class:`FakeHubAuth`: a token names its user, as the
hub's answer would): **before**, the package as it was at ``--before`` (default
the commit before the quotas, extracted with ``git archive`` into a temporary
folder, nothing in the working tree touched), and **after**, this working tree.
Rounds are interleaved (before, after, before, after...) so a busy machine
weighs on both alike. In each round and version, probe students (``probe-NN``,
many, so none of them reaches their own per-minute quota) send one quiz
attempt after another and their latency is timed:

* ``idle``: nobody else;
* ``attempt flood``: meanwhile ``mallory`` sends ``--attempts`` quiz attempts
  from 4 threads at once, as fast as they are answered;
* ``upload flood``: meanwhile ``mallory`` uploads ``--uploads`` notebooks of
  4.9 MB, one after another (the issue's "a 5 MB upload every second", sent
  as fast as they are answered).

It prints, per version and phase, the probes' median and 95th percentile in
ms and what mallory got (kept / 429 / other). ``--json OUT`` writes the same.
In a flood only the probes sent while it runs count: a service that answers
nobody during a flood gets few probes through, and probes sent after it
would only dilute them with idle figures.

The module is also what ``tests/test_hub_quotas.py`` serves the service with
(:func:`serve_in_thread`); timing figures live here, never in a test.
"""
from __future__ import annotations

import argparse
import asyncio
import functools
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PREFIX = "/services/umirobot-quiz/"
#: the commit before the quotas, threads and attempt logs: what "before" measures by default
BEFORE = "43425e2"
QUIZ = "02_servo_motors"
ASSIGNMENT = "01_servo_maths"


class FakeHubAuth:
    """The hub's token check, without a hub: ``tokens`` maps a token to its user model.

    It answers what :class:`jupyterhub.services.auth.HubAuth` answers for a
    valid token (``name``, ``kind``, ``admin``), and None for any other. No
    access scopes are required, so every user it knows may call the service.
    """

    access_scopes: set = set()

    def __init__(self, tokens: dict[str, dict]):
        self.tokens = tokens

    async def get_user(self, handler, sync: bool = False) -> dict | None:
        header = handler.request.headers.get("Authorization", "")
        model = self.tokens.get(header.removeprefix("token ").strip())
        return dict(model) if model else None


def user_tokens(names) -> dict[str, dict]:
    """``{token: model}`` where each token is the user's name (``instructor`` is a hub admin)."""
    return {n: {"name": n, "kind": "user", "admin": n == "instructor"} for n in names}


def serve_in_thread(store, tokens: dict[str, dict], workers: int | None = None):
    """Serve ``store`` with :class:`FakeHubAuth` on a loopback port in a thread of its own.

    Returns ``(base URL, stop)``; ``stop()`` ends the server and its thread.
    """
    from tornado.httpserver import HTTPServer
    from tornado.netutil import bind_sockets

    from umirobot_edu.instructor.hub.service.app import make_app

    ready, box = threading.Event(), {}

    async def main():
        kwargs = {} if workers is None else {"workers": workers}
        app = make_app(store, PREFIX, hub_auth=FakeHubAuth(tokens), **kwargs)
        sockets = bind_sockets(0, "127.0.0.1")
        server = HTTPServer(app, max_body_size=app.settings.get("max_body_size"))
        server.add_sockets(sockets)
        box["port"], box["loop"], box["done"] = sockets[0].getsockname()[1], asyncio.get_running_loop(), asyncio.Event()
        ready.set()
        await box["done"].wait()
        server.stop()

    thread = threading.Thread(target=lambda: asyncio.run(main()), name="quiz-service", daemon=True)
    thread.start()
    if not ready.wait(30):
        raise RuntimeError("the quiz service did not start in 30 s")

    def stop():
        box["loop"].call_soon_threadsafe(box["done"].set)
        thread.join(30)

    return f"http://127.0.0.1:{box['port']}{PREFIX}", stop


# -- the service as a process, of this tree or of an older one ---------------------------------------------
def _serve(data: Path, port: int) -> None:
    """``--serve``: run the service of whatever ``umirobot_edu`` is first on ``sys.path``."""
    from tornado.httpserver import HTTPServer
    from tornado.ioloop import IOLoop

    from umirobot_edu.instructor.hub.service.app import make_app
    from umirobot_edu.instructor.hub.service.store import Store

    from umirobot_edu.instructor.hub.service import store as service_store

    store = Store.from_course(data, ROOT, "", 5_000_000)
    app = make_app(store, PREFIX, hub_auth=FakeHubAuth(user_tokens(_USERS)))
    if hasattr(service_store, "prepare_notebook_check"):
        # this service loads its notebook check in the background as it starts (make_app): measured
        # once that is done, as students meet it; the old one loads it during the first upload, as it does
        service_store.prepare_notebook_check()
    HTTPServer(app, max_body_size=app.settings.get("max_body_size")).listen(port, "127.0.0.1")
    print("serving", flush=True)
    IOLoop.current().start()


_USERS = ["mallory", "instructor"] + [f"probe-{i:02d}" for i in range(100)]


def old_tree(rev: str, into: Path) -> Path:
    """The package as it was at ``rev`` (``git archive``: read-only for the repository)."""
    into.mkdir(parents=True, exist_ok=True)
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "umirobot_edu"], check=True,
                             capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(into)], input=archive, check=True)
    return into


def start_process(tree: Path, data: Path) -> tuple[subprocess.Popen, str]:
    """The service of ``tree`` (a folder holding ``umirobot_edu``) on a free port; ``(process, URL)``."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = dict(os.environ, PYTHONPATH=str(tree))
    proc = subprocess.Popen([sys.executable, __file__, "--serve", str(data), str(port)], env=env,
                            stdout=subprocess.PIPE, text=True, cwd=tempfile.gettempdir())
    if proc.stdout.readline().strip() != "serving":
        proc.kill()
        raise RuntimeError(f"the service of {tree} did not start")
    return proc, f"http://127.0.0.1:{port}{PREFIX}"


# -- the measurement -------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=1)
def big_notebook() -> bytes:
    """Mallory's 4.9 MB notebook (made once, before a flood starts, so its making is not timed as a flood)."""
    import nbformat

    return nbformat.writes(nbformat.v4.new_notebook(
        cells=[nbformat.v4.new_markdown_cell("x" * 4_900_000)])).encode()


def _post(session, url: str, user: str, path: str, **kwargs):
    return session.post(url + path, headers={"Authorization": f"token {user}"}, timeout=120, **kwargs)


def probe_until(url: str, done: threading.Event, minimum: int, start: int) -> tuple[list[float], int]:
    """Probe attempts (latency in ms) until ``done`` and at least ``minimum`` were sent; and non-201s.

    Only probes sent before ``done`` are returned (at least one): a probe sent after the flood ended
    would measure an idle service and hide what the flood did (a service that answers nobody during
    a flood would show few probes, all the more diluted).
    """
    import requests

    from umirobot_edu.course.quiz.format import parse_quiz

    q = parse_quiz(ROOT / "quizzes" / f"{QUIZ}.md").questions[0]
    session, took, refused, i = requests.Session(), [], 0, start
    while not took or not done.is_set() or len(took) < minimum:
        user = _USERS[2 + i % 100]
        i += 1
        t0 = time.perf_counter()
        reply = _post(session, url, user, "api/attempts",
                      json={"quiz": QUIZ, "question": q.id, "choices": list(q.correct_letters)})
        took.append(1000 * (time.perf_counter() - t0))
        refused += reply.status_code != 201
    return took, refused


def flood(url: str, kind: str, n: int, done: threading.Event) -> dict[str, int]:
    """Mallory's flood; the count of each answer she got."""
    import requests

    counts: dict[str, int] = {}

    def one(session, body):
        if kind == "attempts":
            reply = _post(session, url, "mallory", "api/attempts", json=body)
        else:
            reply = _post(session, url, "mallory", f"api/assignments/{ASSIGNMENT}", data=body)
        key = {201: "kept", 429: "429"}.get(reply.status_code, str(reply.status_code))
        counts[key] = counts.get(key, 0) + 1

    try:
        if kind == "attempts":
            from umirobot_edu.course.quiz.format import parse_quiz

            q = parse_quiz(ROOT / "quizzes" / f"{QUIZ}.md").questions[1]
            body = {"quiz": QUIZ, "question": q.id, "choices": [q.letters[0]]}
            sessions = [requests.Session() for _ in range(4)]
            with ThreadPoolExecutor(4) as pool:
                list(pool.map(lambda i: one(sessions[i % 4], body), range(n)))
        else:
            data, session = big_notebook(), requests.Session()
            for _ in range(n):
                one(session, data)
    finally:
        done.set()
    return counts


def phase(url: str, kind: str, n: int, start: int) -> dict:
    done = threading.Event()
    if kind == "idle":
        done.set()
        took, refused = probe_until(url, done, 100, start)
        counts = {}
    else:
        big_notebook()
        with ThreadPoolExecutor(1) as pool:
            flooding = pool.submit(flood, url, kind, n, done)
            took, refused = probe_until(url, done, 0, start)
            counts = flooding.result()
    took.sort()
    return {"median_ms": statistics.median(took), "p95_ms": took[int(0.95 * (len(took) - 1))],
            "max_ms": took[-1], "probes": len(took), "probes_refused": refused, "mallory": counts}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--attempts", type=int, default=600, help="mallory's attempts per flood")
    parser.add_argument("--uploads", type=int, default=12, help="mallory's 4.9 MB uploads per flood")
    parser.add_argument("--before", default=BEFORE, help=f"the revision measured as 'before' (default {BEFORE})")
    parser.add_argument("--json", default=None)
    parser.add_argument("--serve", nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.serve:
        _serve(Path(args.serve[0]), int(args.serve[1]))
        return 0
    results: dict[str, dict[str, list[dict]]] = {"before": {}, "after": {}}
    with tempfile.TemporaryDirectory(prefix="bench-hub-service-") as scratch:
        trees = {"before": old_tree(args.before, Path(scratch) / "before"), "after": ROOT}
        start = 0
        for r in range(args.rounds):
            for version in ("before", "after"):
                data = Path(scratch) / f"data-{version}-{r}"
                proc, url = start_process(trees[version], data)
                try:
                    for kind, n in (("idle", 0), ("attempts", args.attempts), ("uploads", args.uploads)):
                        got = phase(url, kind, n, start)
                        start += got["probes"]
                        results[version].setdefault(kind, []).append(got)
                        print(f"round {r + 1} {version:6} {kind:8}: median {got['median_ms']:6.1f} ms, "
                              f"p95 {got['p95_ms']:6.1f} ms, max {got['max_ms']:6.1f} ms "
                              f"({got['probes']} probes, {got['probes_refused']} "
                              f"refused); mallory: {got['mallory']}", flush=True)
                finally:
                    proc.kill()
                    proc.wait()
                    subprocess.run(["rm", "-rf", str(data)], check=False)
    print("\nanother student's quiz attempt, ms (median of the rounds' medians / of their p95s)")
    print(f"{'phase':10} {'before median':>14} {'before p95':>11} {'after median':>13} {'after p95':>10}  mallory after")
    for kind in ("idle", "attempts", "uploads"):
        row = [statistics.median(x[m] for x in results[v][kind]) for v in ("before", "after")
               for m in ("median_ms", "p95_ms")]
        print(f"{kind:10} {row[0]:14.1f} {row[1]:11.1f} {row[2]:13.1f} {row[3]:10.1f}  "
              f"{results['after'][kind][-1]['mallory']} (before: {results['before'][kind][-1]['mallory']})")
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
