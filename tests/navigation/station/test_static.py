"""The page's files: present, the vendored three.js pinned with its licence, no CDN."""

from __future__ import annotations

import re

from navigation.station.server import STATIC

THREE_VERSION = "0.169.0"


def test_vendored_three_is_pinned_with_its_licence():
    lib = (STATIC / "three.module.min.js").read_text(encoding="utf-8")
    revision = THREE_VERSION.split(".")[1]
    assert re.search(rf'const \w+="{revision}"', lib[:2000]), "three.module.min.js revision"
    assert "MIT License" in (STATIC / "THREE_LICENSE").read_text(encoding="utf-8")
    assert f"three@{THREE_VERSION}" in (STATIC / "VENDOR.md").read_text(encoding="utf-8")


def test_page_loads_only_local_files():
    for name in ("index.html", "station.js", "views.js", "station.css"):
        text = (STATIC / name).read_text(encoding="utf-8")
        assert not re.search(r"""(src|href|import)[^\n]*["']https?://""", text), name
    html = (STATIC / "index.html").read_text(encoding="utf-8")
    for element in ("banner", "lateral", "angle", "depth", "remaining", "markers", "step",
                    "views", "bullseye", "gauge"):  # fmt: skip
        assert f'id="{element}"' in html
