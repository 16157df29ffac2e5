"""Test markers, so that a contributor can run the fast part of the suite in about a minute:

    python -m pytest -m "not slow"

* ``e2e``: end to end, through the command line, subprocesses, real ptys and servers
  (every test under ``tests/e2e/``);
* ``browser``: in headless Chromium (every test under ``tests/browser/``);
* ``bench``: the benchmarks' own tests (every test under ``tests/bench/``);
* ``slow``: all of those, the other test modules listed in ``SLOW``, and single tests
  marked ``@pytest.mark.slow`` in their module.

The README's test command (and ``.ci/run``) runs everything, markers or not. Either runs on
one worker process a core, at most four (pytest-xdist, ``addopts`` in ``pyproject.toml``;
``-n 0``: one process).
"""

from __future__ import annotations

import pytest

FOLDER_MARKERS = {
    "e2e": ("e2e", "slow"),
    "browser": ("browser", "slow"),
    "bench": ("bench", "slow"),
}
# Test modules outside those folders that take long (each more than ~5 s here): real
# servers, ptys and CLI subprocesses among unit tests, fits, big polygons, many envs.
SLOW = {
    "test_calibrate_ir",
    "test_record_hostile",
    "test_live_server",
    "test_live_origin",
    "test_ros2_export",
    "test_rl_envs",
    "test_scenario_big_polygons",
    "test_view_check",
}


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
