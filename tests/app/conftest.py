"""One headless Chromium per module for the dashboard tests (``chromium``; skipped with the
install hint where it is missing, a failure under CI=true). The dashboard helpers are in
tests/dashboards.py."""
import os

import pytest


@pytest.fixture(scope="module")
def chromium():
    from app import browser as br

    reason = br.missing_reason()
    if reason is not None:
        if os.environ.get("CI") == "true":
            pytest.fail(f"browser tests under CI=true: {reason}", pytrace=False)
        pytest.skip(f"browser tests skipped: {reason}")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = br.launch(p)
        yield b
        b.close()
