"""Headless Chromium for the station's browser tests (Debian ``chromium`` + ``chromium-driver``,
driven by selenium; WebGL2 through SwiftShader).  Without them the tests skip, except under
``CI=true`` where they fail (``.ci/run`` installs them).  Screenshots go to
``$DENTNAV_ARTIFACTS`` (default: pytest's temporary directory)."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

WAIT = 120.0  # generous: two shared cores, SwiftShader
FLAGS = ("--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
         "--disable-dev-shm-usage")  # fmt: skip


def browser_paths() -> tuple[str, str] | None:
    """(chromium, chromedriver) when both are installed."""
    chrome = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    return (chrome, driver) if chrome and driver else None


def require_browser() -> tuple[str, str]:
    """The browser's paths, or skip (fail under ``CI=true``)."""
    paths = browser_paths()
    missing = paths is None
    try:
        import selenium  # noqa: F401
    except ImportError:
        missing = True
    if missing:
        msg = "chromium, chromium-driver and selenium are needed for the browser tests"
        if os.environ.get("CI") == "true":
            pytest.fail(msg + " (CI=true: install them, see .ci/run)")
        pytest.skip(msg)
    assert paths is not None
    return paths


def driver(paths: tuple[str, str], window: str = "1400,900", wait: float = WAIT):
    """A headless Chromium session with the station's flags."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = paths[0]
    for flag in (*FLAGS, f"--window-size={window}"):
        opts.add_argument(flag)
    d = webdriver.Chrome(service=Service(paths[1]), options=opts)
    d.set_page_load_timeout(wait)
    d.set_script_timeout(wait)
    return d


def artifacts_dir(tmp_path_factory: pytest.TempPathFactory, name: str) -> Path:
    """Where screenshots go: ``$DENTNAV_ARTIFACTS`` or a temporary ``name`` directory."""
    env = os.environ.get("DENTNAV_ARTIFACTS")
    p = Path(env) if env else tmp_path_factory.mktemp(name)
    p.mkdir(parents=True, exist_ok=True)
    return p
