"""Fixtures of the browser tests: Debian's Chromium driven by Playwright (never ``playwright install``).

Locally they skip, with one line saying why, when Playwright or Chromium is missing; CI sets
``REEDRL_REQUIRE_BROWSER=1`` (``.ci/run``), which turns that skip into a failure.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.human.helpers import chromium_path, kill, make_store, start_server


def _import_anyio_now() -> None:
    """anyio is a pytest plugin, so pytest rewrites its modules on import with ``ast.parse``,
    and anyio imports most of its names lazily, on first use: the label server's first file
    response imports ``anyio._core._fileio`` from the server's thread. In CPython 3.11 the
    AST constructor's recursion-depth counter is shared by the interpreter's threads, so two
    threads parsing at once can fail with "SystemError: AST constructor recursion depth
    mismatch" (python/cpython#106905, pytest-dev/pytest#10763); CI hit it once on
    ``test_record.py``. Every lazy name imported here, in the main thread at collection, leaves
    nothing for a server thread to parse."""
    import anyio

    for name in dir(anyio):
        getattr(anyio, name, None)


_import_anyio_now()


def _unavailable(reason: str) -> None:
    if os.environ.get("REEDRL_REQUIRE_BROWSER") == "1":
        pytest.fail(f"browser tests required (REEDRL_REQUIRE_BROWSER=1) but {reason}")
    pytest.skip(reason)


@pytest.fixture(scope="session")
def browser() -> Iterator[object]:
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _unavailable("playwright is not installed (pip install 'reedrl[dev]')")
    path = chromium_path()
    if path is None:
        _unavailable("no Chromium (apt-get install chromium, or set REEDRL_CHROMIUM)")
    with sync_playwright() as playwright:
        launched = playwright.chromium.launch(
            executable_path=path, headless=True, args=["--autoplay-policy=no-user-gesture-required", "--mute-audio"]
        )
        yield launched
        launched.close()


@pytest.fixture
def toy_server(tmp_path: Path) -> Iterator[tuple[Path, int]]:
    """A labelling server process on a toy run's store with one session of four queries."""
    from reedrl.human.server import free_port

    make_store(tmp_path, queries=4).close()
    port = free_port()
    process = start_server(tmp_path, port)
    try:
        yield tmp_path, port
    finally:
        kill(process)
