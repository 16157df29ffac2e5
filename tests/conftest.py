"""Test markers, so that a contributor can run the fast part of the suite in about a minute:

    python -m pytest -m "not slow"

* ``e2e``: end to end, through the command line, subprocesses, real ptys and servers
  (every test under ``tests/e2e/``);
* ``browser``: in headless Chromium (every test under ``tests/browser/``);
* ``bench``: the benchmarks' own tests (every test under ``tests/bench/``);
* ``slow``: all of those, and the other tests listed in ``SLOW`` (each over ~10 s here).

The README's test command (and ``.ci/run``) runs everything, markers or not.
"""

from __future__ import annotations

import pytest

FOLDER_MARKERS = {
    "e2e": ("e2e", "slow"),
    "browser": ("browser", "slow"),
    "bench": ("bench", "slow"),
}
SLOW: set[str] = set()  # test module names outside those folders that take long


def pytest_configure(config: pytest.Config) -> None:
    for name, text in (
        ("e2e", "end to end through the CLI, subprocesses, ptys and servers"),
        ("browser", "drives headless Chromium"),
        ("bench", "a benchmark's own test"),
        ("slow", "takes more than a few seconds: skip with -m 'not slow'"),
    ):
        config.addinivalue_line("markers", f"{name}: {text}")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        folder = item.path.parent.name
        for marker in FOLDER_MARKERS.get(folder, ()):
            item.add_marker(marker)
        if item.path.stem in SLOW:
            item.add_marker("slow")
