"""Shared test set-up."""
import os

import pytest

# notebooks under tests/ are grading fixtures (some deliberately broken), not lectures
collect_ignore_glob = ["**/*.ipynb"]

IN_CI = os.environ.get("CI") == "true"


def require_tool(available: bool, what: str, install: str) -> None:
    """Skip on a laptop when a tool is missing; in CI that is a failure."""
    if available:
        return
    message = f"{what} is not available; install it with: {install}"
    if IN_CI:
        pytest.fail(f"CI must run this test: {message}")
    pytest.skip(message)
