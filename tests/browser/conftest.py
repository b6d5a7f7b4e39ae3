"""Headless Chromium via Playwright at phone viewports; skipped cleanly when either is missing."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import pytest
from gui_helpers import VIEWPORTS, Phone, chromium_path, launch_args
from protocol_double import ProtocolDouble


# Module scope, not session: Playwright's sync API keeps its event loop "running" in this
# thread while it lives, which would break every asyncio test collected after the browser ones.
@pytest.fixture(scope="module")
def browser() -> Iterator[Any]:
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("playwright is not installed (pip install playwright)")
    path = chromium_path()
    if path is None:
        pytest.skip("chromium is not installed (apt-get install chromium)")
    with sync_playwright() as pw:
        launched = pw.chromium.launch(executable_path=path, args=launch_args())
        yield launched
        launched.close()


@pytest.fixture
def new_phone(browser: Any) -> Iterator[Callable[..., Phone]]:
    """Factory of phones: each a fresh browser context with its own storage, touch on."""
    contexts: list[Any] = []

    def make(viewport: str = "phone_portrait") -> Phone:
        context = browser.new_context(
            viewport=VIEWPORTS[viewport], has_touch=True, is_mobile=True, device_scale_factor=2
        )
        context.set_default_timeout(15000)
        contexts.append(context)
        return Phone(context.new_page())

    yield make
    for context in contexts:
        context.close()


@pytest.fixture
def double(request: pytest.FixtureRequest) -> Iterator[ProtocolDouble]:
    """The GUI's server stand-in, paired with the test module's ``TOKEN``."""
    server = ProtocolDouble(request.module.TOKEN).start()
    yield server
    server.stop()


@pytest.fixture
def phone(new_phone: Callable[..., Phone], double: ProtocolDouble) -> Phone:
    """A tall phone paired with the double, its picture live, holding control (a module may
    define its own ``phone``)."""
    p = new_phone("phone_tall")
    p.page.goto(f"{double.url}/#token={double.token}")
    p.wait_frames(2)
    p.page.wait_for_function("document.body.dataset.controller === 'true'")
    return p
