"""khsim: a Khepera II tabletop simulator built on PyBullet.

Public API::

    from khsim import Simulation, load_scenario
    sim = Simulation(load_scenario("paper-table1"), seed=1)
    sim.robots[0].set_wheel_speeds(100.0, 100.0)
    sim.step(1.0)
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__all__ = ["Simulation", "load_scenario", "Scenario", "__version__"]

if TYPE_CHECKING:
    from khsim.sim.scenario import Scenario, load_scenario
    from khsim.sim.simulation import Simulation


def _version() -> str:
    """One source: pyproject.toml's version, as installed (read on first use: importing
    ``importlib.metadata`` costs a tenth of a second, every command line's start-up)."""
    from importlib import metadata

    try:
        return metadata.version("khsim")
    except metadata.PackageNotFoundError:  # a source tree that was never installed
        return "0+unknown"


def __getattr__(name: str) -> Any:
    # Lazy imports keep `import khsim` cheap (PyBullet loads only when a world is built).
    if name == "__version__":
        globals()["__version__"] = version = _version()
        return version
    if name in ("load_scenario", "Scenario"):
        from khsim.sim import scenario

        return getattr(scenario, name)
    if name == "Simulation":
        from khsim.sim.simulation import Simulation

        return Simulation
    raise AttributeError(name)
