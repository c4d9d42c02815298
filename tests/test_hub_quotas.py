"""The ``umirobot-quiz`` service is fair: per-user quotas (429), attempts appended, requests handled at once.

The service runs in a thread of this process with a stand-in for the hub's
token check (``benchmarks/bench_hub_service.py``'s ``serve_in_thread`` and
``FakeHubAuth``: a token is its user's name), so no JupyterHub is needed.
Quotas are set small so that a few requests reach them. Nothing here is timed:
during a flood the test asserts that another student's requests are answered,
and answered right; how fast is the benchmark's business
(``docs/deploy.md``). Waits are for conditions (an answer, a line in a file),
never a fixed sleep.
"""
from __future__ import annotations

import hashlib
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections import Counter
from dataclasses import replace
from pathlib import Path
from urllib.parse import urlsplit

import hub_support
import nbformat
import pytest
import requests

from umirobot_edu.course.quiz.format import parse_quiz
from umirobot_edu.instructor.hub.quotas import QuotaExceeded, Quotas, SlidingWindow
from umirobot_edu.instructor.hub.service.store import Store

ROOT = Path(__file__).resolve().parents[1]
QUIZ = "02_servo_motors"
ASSIGNMENTS = ("01_servo_maths", "02_quaternions")
MAX_UPLOAD = 200_000
USERS = ("alice", "bob", "mallory", "instructor")
OFF = Quotas(attempts_per_minute=0, uploads_per_hour=0, upload_bytes_per_hour=0, stored_bytes=0, in_flight=0)


def _question(i: int = 0):
    return parse_quiz(ROOT / "quizzes" / f"{QUIZ}.md").questions[i]


def _right(i: int = 0) -> dict:
    q = _question(i)
    return {"quiz": QUIZ, "question": q.id, "choices": list(q.correct_letters)}


def _wrong(i: int = 0) -> dict:
    q = _question(i)
    return {"quiz": QUIZ, "question": q.id, "choices": [next(c for c in q.letters if c not in q.correct_letters)]}


def _notebook(size: int, mark: str = "") -> bytes:
    """A valid notebook of about ``size`` bytes (``mark`` makes two of one size differ)."""
    return nbformat.writes(nbformat.v4.new_notebook(
        cells=[nbformat.v4.new_markdown_cell(mark + "x" * max(0, size - 200 - len(mark)))])).encode()


def _log(store: Store, user: str) -> Path:
    return store.responses_dir / f"{QUIZ}__{user}.jsonl"


def _records(path: Path) -> list[dict]:
    """The attempt lines of a response log (its header line left out); every line must be JSON."""
    lines = path.read_bytes().splitlines(keepends=True)
    assert all(line.endswith(b"\n") for line in lines), "a line of the log is not whole"
    return [json.loads(line) for line in lines[1:]]


def _verified(store: Store, user: str) -> tuple[int, str]:
    """``(attempts the grader counts, its verdict)`` for ``user``'s collected file, checked with the server's key."""
    from umirobot_edu.instructor.quiz.keys import verify_chain

    data = store.all_responses()[f"{QUIZ}__{user}.json"]
    check = verify_chain(data, QUIZ, None, store.server_key)
    assert data["chain"]["count"] == len(data["attempts"])
    return check.counted, check.verified


@pytest.fixture
def service(tmp_path):
    """``serve(quotas, data=...)``: a store with those quotas served in a thread; ``(base URL, store)``."""
    bench = hub_support.bench("bench_hub_service")
    stops = []

    def serve(quotas: Quotas, data: Path | None = None):
        store = Store.from_course(data or tmp_path / "data", ROOT, "", MAX_UPLOAD, quotas)
        url, stop = bench.serve_in_thread(store, bench.user_tokens(USERS))
        stops.append(stop)
        return url, store

    yield serve
    for stop in stops:
        stop()


def _post(url: str, user: str, path: str, session=None, **kwargs) -> requests.Response:
    return (session or requests).post(url + path, headers={"Authorization": f"token {user}"}, timeout=60, **kwargs)


def _attempt(url: str, user: str, body: dict, session=None) -> requests.Response:
    return _post(url, user, "api/attempts", session, json=body)


def _upload(url: str, user: str, assignment: str, data: bytes, session=None) -> requests.Response:
    return _post(url, user, f"api/assignments/{assignment}", session, data=data)


def _refused(reply: requests.Response, *words: str) -> str:
    """Assert ``reply`` is a 429 with a whole-seconds Retry-After and a message naming ``words``."""
    assert reply.status_code == 429, (reply.status_code, reply.text)
    assert int(reply.headers["Retry-After"]) >= 1
    message = reply.json()["message"]
    for word in words:
        assert word in message, (word, message)
    return message


# ------------------------------------------------------------------ the quotas' text and windows
def test_quotas_parse_and_name_what_is_wrong():
    assert Quotas.parse("") == Quotas() and Quotas.parse(" , ") == Quotas()
    q = Quotas.parse("attempts_per_minute=60, uploads_per_hour=0,upload_bytes_per_hour=30_000_000")
    assert (q.attempts_per_minute, q.uploads_per_hour, q.upload_bytes_per_hour) == (60, 0, 30_000_000)
    assert q.stored_bytes == Quotas().stored_bytes  # not given: its default
    assert Quotas.parse(q.describe()) == q
    known = [name for name in Quotas().describe().replace("=", ",").split(",")[::2]]
    with pytest.raises(ValueError) as err:
        Quotas.parse("attempts_per_minute=5,atempts_per_hour=5")
    assert "'atempts_per_hour'" in str(err.value) and all(name in str(err.value) for name in known)
    for bad in ("attempts_per_minute=-1", "attempts_per_minute=lots", "attempts_per_minute", "in_flight=2.5"):
        with pytest.raises(ValueError) as err:
            Quotas.parse(bad)
        assert repr(bad) in str(err.value) and "whole number >= 0" in str(err.value)
    with pytest.raises(ValueError, match="given twice"):
        Quotas.parse("in_flight=2,in_flight=3")


def test_bad_quotas_stop_the_service_and_the_hub_config(tmp_path, capsys):
    from traitlets.config import Config

    from umirobot_edu.instructor.hub.service import app as service
    from umirobot_edu.instructor.hub.config import HubSettings, configure

    with pytest.raises(SystemExit) as code:
        service.main(["--course", str(ROOT), "--data", str(tmp_path / "d"), "--port", "1",
                      "--quotas", "uploads_per_day=3"])
    err = capsys.readouterr().err
    assert code.value.code == 2 and "'uploads_per_day'" in err and "uploads_per_hour" in err
    assert not (tmp_path / "d").exists()  # refused before anything was made
    with pytest.raises(ValueError, match="unknown quota 'attempts'"):
        configure(Config(), HubSettings("http://127.0.0.1:9000", tmp_path, tmp_path, tmp_path, None, "chp",
                                        service_course=ROOT, service_port=9002, service_quotas="attempts=3"))
    c = Config()
    configure(c, HubSettings("http://127.0.0.1:9000", tmp_path, tmp_path, tmp_path, None, "chp",
                             service_course=ROOT, service_port=9002, service_quotas="attempts_per_minute=60"))
    command = c.JupyterHub.services[0]["command"]
    assert command[command.index("--quotas") + 1] == "attempts_per_minute=60"


def test_sliding_window_counts_refuses_gives_back_and_forgets():
    now = [1000.0]
    window = SlidingWindow(3, 60, "quiz attempts", "attempts_per_minute", clock=lambda: now[0])
    first = window.take("alice")
    now[0] += 10
    window.take("alice")
    window.take("alice")
    with pytest.raises(QuotaExceeded) as err:
        window.take("alice")
    assert "attempts_per_minute" in str(err.value) and "at most 3" in str(err.value)
    assert err.value.retry_after_s == 50  # when the first of the three leaves the window
    window.take("bob")  # every user has their own window
    window.give_back("alice", first)
    window.take("alice")  # the place given back
    now[0] += 61
    for _ in range(3):
        window.take("alice")  # the window has moved on
    with pytest.raises(QuotaExceeded, match="this request alone is 5"):
        SlidingWindow(4, 3600, "bytes uploaded", "upload_bytes_per_hour").take("alice", 5)
    SlidingWindow(0, 60, "quiz attempts").take("alice", 10**9)  # 0: no limit


# ------------------------------------------------------------------ 429s over HTTP
def test_attempts_over_the_per_minute_quota_get_429_and_store_nothing(service):
    url, store = service(Quotas(attempts_per_minute=3))
    for body in (_right(), _wrong(1)):
        reply = _attempt(url, "alice", body)
        assert reply.status_code == 201 and reply.json()["student"] == "alice", reply.text
    # a body naming another student is refused, and counts against the quota all the same
    reply = _attempt(url, "alice", dict(_right(), student="bob"))
    assert reply.status_code == 403 and "bob" in reply.json()["message"]
    stored = _log(store, "alice").read_bytes()
    for body in (_right(), dict(_right(), student="bob")):
        message = _refused(_attempt(url, "alice", body), "attempts_per_minute", "at most 3")
        assert "try again in" in message
    assert _log(store, "alice").read_bytes() == stored and len(_records(_log(store, "alice"))) == 2
    assert not _log(store, "bob").exists()
    assert _attempt(url, "bob", _right()).status_code == 201  # bob's own quota is untouched
    assert [r["question"] for r in _records(_log(store, "bob"))] == [_question(0).id]
    # an attempt is small: a large body is refused, not read into memory
    big = _post(url, "bob", "api/attempts", data=b"{" + b" " * 20_000 + b"}")
    assert big.status_code == 413 and "at most" in big.json()["message"]


def test_uploads_over_the_count_or_the_bytes_get_429_and_store_nothing(service, tmp_path):
    nb = _notebook(50_000)
    url, store = service(Quotas(uploads_per_hour=2, upload_bytes_per_hour=0, stored_bytes=0))
    for _ in range(2):
        assert _upload(url, "alice", ASSIGNMENTS[0], nb).status_code == 201
    _refused(_upload(url, "alice", ASSIGNMENTS[0], nb), "uploads_per_hour", "at most 2")
    _refused(_upload(url, "alice", ASSIGNMENTS[1], nb), "uploads_per_hour")  # every assignment counts
    folder = store.data_dir / "submissions" / ASSIGNMENTS[0] / "alice"
    assert sorted(p.name for p in folder.iterdir()) == ["0001.ipynb", "0002.ipynb", "log.jsonl"]
    assert not (store.data_dir / "submissions" / ASSIGNMENTS[1]).exists()
    assert _upload(url, "bob", ASSIGNMENTS[0], nb).status_code == 201

    url, store = service(Quotas(uploads_per_hour=0, upload_bytes_per_hour=2 * len(nb) + len(nb) // 2,
                                stored_bytes=0), data=tmp_path / "bytes")
    for _ in range(2):
        assert _upload(url, "alice", ASSIGNMENTS[0], nb).status_code == 201
    _refused(_upload(url, "alice", ASSIGNMENTS[0], nb), "upload_bytes_per_hour", "bytes uploaded")
    assert _upload(url, "alice", ASSIGNMENTS[0], _notebook(len(nb) // 3)).status_code == 201  # what is left fits
    assert len((store.data_dir / "submissions" / ASSIGNMENTS[0] / "alice" / "log.jsonl")
               .read_text().splitlines()) == 3


def test_stored_bytes_over_the_quota_get_429_also_after_a_restart(service, tmp_path):
    nb = _notebook(50_000)
    quotas = Quotas(uploads_per_hour=0, upload_bytes_per_hour=0, stored_bytes=2 * len(nb) + 100)
    url, store = service(quotas)
    assert _upload(url, "alice", ASSIGNMENTS[0], nb).status_code == 201
    assert _upload(url, "alice", ASSIGNMENTS[1], nb).status_code == 201  # the quota is over every assignment
    reply = _upload(url, "alice", ASSIGNMENTS[0], nb)
    assert reply.status_code == 429 and "would pass the limit" in reply.json()["message"], reply.text
    assert [p.name for p in (store.data_dir / "submissions" / ASSIGNMENTS[0] / "alice").iterdir()
            if p.suffix == ".ipynb"] == ["0001.ipynb"]
    assert store.stored_bytes("alice") == 2 * len(nb)
    # the bytes kept are read from the disk: a restarted service refuses too, and bob is not held by alice's
    url, store = service(quotas, data=store.data_dir)
    assert _upload(url, "alice", ASSIGNMENTS[0], nb).status_code == 429
    assert _upload(url, "bob", ASSIGNMENTS[0], nb).status_code == 201


def _address(url: str) -> tuple[str, int, str]:
    """``(host, port, path)`` of the service's base URL, for a raw connection to it."""
    parts = urlsplit(url)
    return parts.hostname, parts.port, parts.path


def _hold_an_upload_open(url: str, user: str) -> socket.socket:
    """An upload whose body never comes: the service is handling it (its quotas counted) until it is closed.

    ``Expect: 100-continue`` makes tornado answer once the request was admitted (``prepare`` done), so
    this returns only when the request holds its place.
    """
    host, port, base = _address(url)
    path = base + f"api/assignments/{ASSIGNMENTS[0]}"
    sock = socket.create_connection((host, port), timeout=30)
    sock.sendall(f"POST {path} HTTP/1.1\r\nHost: {host}:{port}\r\nAuthorization: token {user}\r\n"
                 "Content-Type: application/octet-stream\r\nContent-Length: 100000\r\n"
                 "Expect: 100-continue\r\n\r\n".encode())
    assert sock.recv(100).startswith(b"HTTP/1.1 100"), "the service did not admit the upload"
    sock.sendall(b"{")
    return sock


def test_requests_of_one_user_at_once_are_limited_and_a_closed_one_frees_its_place(service):
    url, store = service(replace(OFF, in_flight=2))
    held = [_hold_an_upload_open(url, "alice") for _ in range(2)]
    try:
        _refused(_attempt(url, "alice", _right()), "in_flight", "at most 2")
        assert _attempt(url, "bob", _right()).status_code == 201
    finally:
        for sock in held:
            sock.close()
    # the connections are gone before their bodies came: their places are given back (else alice is locked out)
    deadline = time.monotonic() + 20
    while (reply := _attempt(url, "alice", _right())).status_code == 429 and time.monotonic() < deadline:
        pass
    assert reply.status_code == 201, reply.text
    assert not (store.data_dir / "submissions").exists()  # the unfinished uploads stored nothing


def test_a_request_refused_before_its_body_is_read_tells_the_client_the_connection_closes(service):
    """Tornado closes a connection whose request body it did not read (a 403 in prepare): unless the answer
    says ``Connection: close``, a client keeping connections alive sends its next request down the closed
    one. configurable-http-proxy does, so a student's answer right after it failed with the proxy's 503
    "socket hang up" (seen in test_hub_service). An admitted request keeps its connection."""
    import http.client

    url, store = service(OFF)
    host, port, path = _address(url)
    body = json.dumps(_right()).encode()
    for token, route, data in (("stranger", "api/attempts", body), ("", "api/attempts", body),
                               ("stranger", f"api/assignments/{ASSIGNMENTS[0]}", _notebook(5_000))):
        conn = http.client.HTTPConnection(host, port, timeout=30)
        conn.request("POST", path + route, body=data,
                     headers={"Authorization": f"token {token}", "Content-Type": "application/json"})
        reply = conn.getresponse()
        reply.read()
        assert reply.status == 403 and reply.getheader("Connection") == "close", (route, reply.getheaders())
        conn.close()
    conn = http.client.HTTPConnection(host, port, timeout=30)
    for _ in range(2):  # both down one connection
        conn.request("POST", path + "api/attempts", body=body,
                     headers={"Authorization": "token alice", "Content-Type": "application/json"})
        reply = conn.getresponse()
        reply.read()
        assert reply.status == 201 and reply.getheader("Connection") != "close", reply.getheaders()
    conn.close()
    assert len(_records(_log(store, "alice"))) == 2


# ------------------------------------------------------------------ a flood
def test_another_students_attempt_and_upload_are_answered_while_mallory_floods(service):
    quotas = Quotas(attempts_per_minute=10, uploads_per_hour=3, upload_bytes_per_hour=0, stored_bytes=0, in_flight=2)
    url, store = service(quotas)
    stop = threading.Event()
    got: Counter = Counter()
    messages: set[str] = set()
    lock = threading.Lock()

    def note(kind: str, reply: requests.Response) -> None:
        with lock:
            got[kind, reply.status_code] += 1
            if reply.status_code == 429:
                messages.add(reply.json()["message"])

    def attempts(i: int) -> None:
        session = requests.Session()
        n = 0
        while not stop.is_set():
            n += 1
            # every third one names alice: it must never land in her file
            body = dict(_wrong(1), student="alice") if n % 3 == 0 else _wrong(1)
            note("attempt", _attempt(url, "mallory", body, session))

    def uploads() -> None:
        session, big = requests.Session(), _notebook(MAX_UPLOAD - 1000, "mallory")
        while not stop.is_set():
            note("upload", _upload(url, "mallory", ASSIGNMENTS[0], big, session))

    threads = [threading.Thread(target=attempts, args=(i,), daemon=True) for i in range(4)]
    threads.append(threading.Thread(target=uploads, daemon=True))
    for t in threads:
        t.start()
    try:
        # the flood is on: mallory is refused by each of her quotas (a short poll: the floods run meanwhile)
        def refused_by(*names: str) -> bool:
            with lock:
                return all(any(name in m for m in messages) for name in names)

        wanted = ("attempts_per_minute", "uploads_per_hour", "in_flight")
        deadline = time.monotonic() + 20
        while not refused_by(*wanted) and time.monotonic() < deadline:
            time.sleep(0.01)
        assert refused_by(*wanted), (got, messages)
        mine = _notebook(30_000, "alice's own")
        answers = [_attempt(url, "alice", _right(0)), _attempt(url, "alice", _wrong(1)),
                   _upload(url, "alice", ASSIGNMENTS[0], mine), _attempt(url, "bob", _right(2))]
        assert all(t.is_alive() for t in threads)  # still flooding while alice and bob were answered
    finally:
        stop.set()
        for t in threads:
            t.join(60)
    assert [a.status_code for a in answers] == [201, 201, 201, 201], [a.text for a in answers]
    right, wrong, upload, bobs = (a.json() for a in answers)
    assert right["student"] == "alice" and right["correct"] and right["explanation"] == _question(0).explanation
    assert wrong["student"] == "alice" and not wrong["correct"] and wrong["explanation"] is None
    assert bobs["student"] == "bob" and bobs["correct"]
    assert upload["student"] == "alice" and upload["sha256"] == hashlib.sha256(mine).hexdigest()
    kept = store.data_dir / "submissions" / ASSIGNMENTS[0] / "alice" / upload["file"]
    assert kept.read_bytes() == mine

    # mallory got answers, never a dropped connection: kept, refused as another's (403) or over quota (429)
    assert set(got) <= {("attempt", 201), ("attempt", 403), ("attempt", 429), ("upload", 201), ("upload", 429)}, got
    assert got["attempt", 201] + got["attempt", 403] == quotas.attempts_per_minute  # each counted once
    assert got["upload", 201] == quotas.uploads_per_hour
    assert len(_records(_log(store, "mallory"))) == got["attempt", 201]
    assert len((store.data_dir / "submissions" / ASSIGNMENTS[0] / "mallory" / "log.jsonl")
               .read_text().splitlines()) == quotas.uploads_per_hour
    # alice's and bob's files hold their own attempts only, and verify
    assert [(r["question"], r["choices"]) for r in _records(_log(store, "alice"))] == \
        [(_right(0)["question"], _right(0)["choices"]), (_wrong(1)["question"], _wrong(1)["choices"])]
    assert _verified(store, "alice") == (2, "server") and _verified(store, "bob") == (1, "server")
    assert _verified(store, "mallory") == (got["attempt", 201], "server")


# ------------------------------------------------------------------ attempts are appended
def test_each_attempt_appends_one_line_and_leaves_the_earlier_bytes_alone(service):
    url, store = service(OFF)
    before = b""
    for i in range(6):
        answer = _attempt(url, "alice", _right(i % 3) if i % 2 else _wrong(i % 3)).json()
        now = _log(store, "alice").read_bytes()
        assert now.startswith(before) and now.count(b"\n") == before.count(b"\n") + 1 + (i == 0)  # + header
        line = json.loads(now[len(before):].splitlines()[-1])
        assert line["id"] == answer["attempt"] and line["seq"] == i and answer["attempts"] == i + 1
        before = now
    header = json.loads(before.splitlines()[0])
    assert header["quiz"] == QUIZ and header["student"] == "alice"
    assert _verified(store, "alice") == (6, "server")


def test_attempts_appended_at_once_are_all_kept_in_order(tmp_path):
    store = Store.from_course(tmp_path / "data", ROOT, "", MAX_UPLOAD, OFF)
    start = threading.Barrier(8)

    def send(i: int) -> list[str]:
        start.wait()
        return [store.record_attempt("alice", _right(i % 3))["attempt"] for _ in range(10)]

    results: list[list[str]] = [[] for _ in range(8)]
    threads = [threading.Thread(target=lambda i=i: results.__setitem__(i, send(i))) for i in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    records = _records(_log(store, "alice"))
    assert sorted(r["id"] for r in records) == sorted(a for r in results for a in r) and len(records) == 80
    assert [r["seq"] for r in records] == list(range(80))
    for r in results:  # each thread's own attempts in the order it sent them
        order = [next(j for j, rec in enumerate(records) if rec["id"] == a) for a in r]
        assert order == sorted(order)
    assert _verified(store, "alice") == (80, "server")


def test_a_failed_write_is_cut_back_and_a_torn_tail_set_aside_on_restart(tmp_path, monkeypatch):
    data = tmp_path / "data"
    store = Store.from_course(data, ROOT, "", MAX_UPLOAD, OFF)
    for i in range(2):
        store.record_attempt("alice", _right(i))
    log = _log(store, "alice")
    good = log.read_bytes()

    def full_disk(fd):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "fdatasync", full_disk)
    with pytest.raises(OSError):
        store.record_attempt("alice", _right(2))
    monkeypatch.undo()
    assert log.read_bytes() == good  # the refused attempt left nothing behind
    assert store.record_attempt("alice", _right(2))["attempts"] == 3
    assert _verified(store, "alice") == (3, "server")

    # the service killed in the middle of a line: a restarted one keeps every whole line and goes on
    good = log.read_bytes()
    with open(log, "ab") as fh:
        fh.write(b'{"id": "half", "question": "per')
    restarted = Store.from_course(data, ROOT, "", MAX_UPLOAD, OFF)
    assert restarted.record_attempt("alice", _wrong(0))["attempts"] == 4
    assert log.read_bytes().startswith(good) and len(_records(log)) == 4
    (torn,) = log.parent.glob(f"{log.name}.torn-*")
    assert torn.read_bytes() == b'{"id": "half", "question": "per'
    assert _verified(restarted, "alice") == (4, "server")


KILLED = r"""
import sys
from pathlib import Path
sys.path.insert(0, sys.argv[1])
from umirobot_edu.course.quiz.format import parse_quiz
from umirobot_edu.instructor.hub.quotas import Quotas
from umirobot_edu.instructor.hub.service.store import Store
store = Store.from_course(Path(sys.argv[2]), Path(sys.argv[1]), "", 200000, Quotas(0, 0, 0, 0, 0))
q = parse_quiz(Path(sys.argv[1]) / "quizzes" / "02_servo_motors.md").questions[0]
while True:
    store.record_attempt("alice", {"quiz": "02_servo_motors", "question": q.id, "choices": list(q.correct_letters)})
"""


def test_a_service_killed_while_appending_loses_no_earlier_attempt(tmp_path):
    data = tmp_path / "data"
    proc = subprocess.Popen([sys.executable, "-c", KILLED, str(ROOT), str(data)])
    log = data / "responses" / f"{QUIZ}__alice.jsonl"
    try:
        deadline = time.monotonic() + 30
        while (not log.exists() or log.read_bytes().count(b"\n") < 20) and time.monotonic() < deadline:
            assert proc.poll() is None, "the appending process ended by itself"
            time.sleep(0.02)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(30)
    assert log.read_bytes().count(b"\n") >= 20, "the appending process wrote too little in 30 s"
    whole = log.read_bytes()
    whole = whole[:whole.rfind(b"\n") + 1]
    restarted = Store.from_course(data, ROOT, "", MAX_UPLOAD, OFF)
    n = whole.count(b"\n") - 1
    assert restarted.record_attempt("alice", _right())["attempts"] == n + 1
    assert log.read_bytes().startswith(whole)
    assert [r["seq"] for r in _records(log)] == list(range(n + 1))
    assert _verified(restarted, "alice") == (n + 1, "server")


def test_an_older_services_response_file_is_converted_once(tmp_path):
    from umirobot_edu.course.quiz.student import new_attempt, save_responses

    store = Store.from_course(tmp_path / "data", ROOT, "", MAX_UPLOAD, OFF)
    quiz = store.quizzes[QUIZ]
    old = store.responses_dir / f"{QUIZ}__alice.json"
    store.responses_dir.mkdir()
    q = _question(0)
    save_responses(old, QUIZ, quiz.digest, "alice", [new_attempt(q.id, q.correct_letters, seq=i) for i in range(2)],
                   key=store.server_key, signer="server")
    (store.responses_dir / f"{QUIZ}__bob.json").write_text("{not json")  # unreadable: kept aside, never lost
    assert store.record_attempt("alice", _wrong(1))["attempts"] == 3
    assert (store.responses_dir / f"{QUIZ}__alice.json.converted").exists() and not old.exists()
    files = store.all_responses()
    assert list(files) == [f"{QUIZ}__alice.json"] and _verified(store, "alice") == (3, "server")
    (aside,) = store.responses_dir.glob(f"{QUIZ}__bob.json.unreadable-*")
    assert aside.read_text() == "{not json"
