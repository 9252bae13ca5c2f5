"""Shared fixtures: one context for the suite, and the library's warnings (Vulkan validation messages
included, with STDGEN_VALIDATION=1) collected so any of them fails the test that caused it."""

import threading

import pytest

import stdgen

_messages = []
_lock = threading.Lock()


def _log(level, message):
    with _lock:
        _messages.append((level, message))


@pytest.fixture(scope="session", autouse=True)
def _log_callback():
    stdgen.set_log_callback(_log, max_level=2)  # errors and warnings
    yield
    stdgen.set_log_callback(None)


@pytest.fixture(autouse=True)
def no_library_warnings():
    with _lock:
        _messages.clear()
    yield
    with _lock:
        seen = list(_messages)
    assert not seen, f"stdgen logged errors or warnings (validation messages fail a test): {seen}"


@pytest.fixture(scope="session")
def ctx():
    with stdgen.Context() as c:
        yield c
