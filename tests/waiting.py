"""Waiting on a condition in tests: generous deadlines, never a timing assertion."""
import time


def wait_until(predicate, what: str, timeout: float = 60.0, poll: float = 0.005):
    """Poll ``predicate`` until it returns something truthy, and return that.

    The deadline only bounds a hang (the machines are noisy); reaching it
    fails the test with ``what`` in the message.
    """
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(poll)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")
