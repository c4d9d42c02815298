"""Shared test set-up."""
import os

import pytest

# notebooks under tests/ are grading fixtures (some deliberately broken), not lectures; the
# submissions' Python files are hostile on purpose and must never be imported by --doctest-modules
collect_ignore_glob = ["**/*.ipynb", "grading_submissions/*"]

IN_CI = os.environ.get("CI") == "true"


def require_tool(available: bool, what: str, install: str) -> None:
    """Skip on a laptop when a tool is missing; in CI that is a failure."""
    if available:
        return
    message = f"{what} is not available; install it with: {install}"
    if IN_CI:
        pytest.fail(f"CI must run this test: {message}")
    pytest.skip(message)
