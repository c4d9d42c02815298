"""The hub's load test (``benchmarks/bench_hub_load.py``) as a smoke test: one user, a few seconds.

The sizing itself is measured by hand with the benchmark (``docs/deploy.md``); CI checks that it runs and
that its report is sane. The benchmark's own function starts the demo hub with u01 (the
students' environment from ``build_environment``, cached in
``UMIROBOT_HUB_CACHE`` or the default cache, as the other hub tests), spawns
its server through the REST API with the admin's token, runs lecture 12's
control loop with the viewer in its kernel and stops everything.
The report must be sane: the server started, each sandbox's memory positive
and bounded, every loop made progress and its viewer's messages reached the
client, the hub's three processes measured, nothing left running.

Needs what ``tests/test_hub.py`` needs (JupyterHub, configurable-http-proxy,
bubblewrap); skips without them except in CI. ``pytest -s`` prints the figures.
"""
from __future__ import annotations

import os
from pathlib import Path

import hub_support
import pytest
from conftest import require_tool

ROOT = Path(__file__).resolve().parents[1]
USERS = 1
SECONDS = 8.0


def test_too_many_users_are_refused_before_anything_starts():
    bench = hub_support.bench()
    with pytest.raises(bench.LoadTestError, match="concurrent spawn limit"):
        bench.run_load_test(bench.MAX_USERS + 1, 5)
    with pytest.raises(bench.LoadTestError, match=r"available: at most \d+ users"):
        bench.run_load_test(3, 5, per_user_mb=1e12)
    with pytest.raises(bench.LoadTestError, match="--seconds"):
        bench.run_load_test(1, 0)


def test_one_user_runs_lecture_12s_loop_with_the_viewer_on_the_hub(tmp_path):
    import psutil

    from umirobot_edu.instructor.hub import demo
    from umirobot_edu.instructor.hub.environment import copy_source

    missing = demo.problems()
    require_tool(not missing, "the demo hub's tools (" + "; ".join(missing) + ")", "./course test (as root)")
    bench = hub_support.bench()
    cache = os.environ.get("UMIROBOT_HUB_CACHE")  # else the default cache, shared with the other hub tests
    source = copy_source(ROOT, tmp_path / "course")  # one snapshot: the working tree may change meanwhile
    report = bench.run_load_test(USERS, SECONDS, cache_dir=cache, source=source, log=lambda line: None)
    bench.print_report(report)

    per = report["per_user"]
    assert sorted(per) == ["u01"]
    assert report["memory_metric"] in ("pss", "rss")
    for user, p in per.items():
        assert 0 < p["start_s"] < 120, (user, p)
        # a sandbox: bwrap, the Jupyter server, then the kernel with numpy, cvxpy, matplotlib and the viewer
        assert 20 < p["idle_mb"] < 1000, (user, p)
        assert p["idle_mb"] < p["loop_mb"] < 2000, (user, p)
        assert p["loop_rss_mb"] >= p["loop_mb"] * 0.99, (user, p)  # PSS splits shared pages: never above RSS
        # progress at a real rate (the exact 84 Hz depends on the machine's load), the viewer drawing each step
        assert 10 < p["steps_per_s"] <= report["rate_hz"] * 1.05, (user, p)
        # the view is drawn at the display's rate, not the loop's: at most 30 frames a second, one message
        # each, every one decoded by the simulated front end
        assert 0 < p["viewer_frames_sent"] <= 31 * SECONDS + 1 and p["viewer_batches_sent"] <= 3, (user, p)
        assert p["viewer_messages_received_per_s"] > 5 and p["frames_applied_per_s"] > 5, (user, p)
        assert p["decode_errors"] == 0, (user, p)
        assert 0 < p["sandbox_cpu_cores"] < psutil.cpu_count() + 0.5, (user, p)
    for name in ("hub", "proxy", "service"):
        assert 10 < report["hub_memory_mb_loop"][name] < 1000, report["hub_memory_mb_loop"]
    assert report["left_processes"] == [] and report["killed_after_stop"] == [], report
    # independently of the report: no server of u01 and nothing from the hub's folders runs anywhere
    for p in psutil.process_iter(["name", "cmdline"]):
        try:
            assert report["scratch_dir"] not in " ".join(p.info["cmdline"] or []), p
            if p.info["name"] == "bwrap":
                assert p.environ().get("JUPYTERHUB_USER") not in per, p
        except psutil.Error:
            continue
