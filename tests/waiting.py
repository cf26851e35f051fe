"""Polling for the integration tests: wait until the processes under test show something."""

import time

import pytest


def wait_for(condition, timeout_s, what, every=None, poll_s=0.02):
    """Poll ``condition`` (calling ``every`` meanwhile) until true; fail naming ``what`` after
    timeout_s (a callable ``what`` is asked then, so
    the message can show the state at the timeout)."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out waiting for {what() if callable(what) else what}")
        if every is not None:
            every()
        time.sleep(poll_s)
