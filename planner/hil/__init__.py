"""The HIL client: plan with :mod:`planner` and drive Khepera IIs over their serial links.

Real robots on ``/dev/ttyUSB*`` and the emulator's ptys look the same from here: nothing in
this package knows the simulator (``khsim drive`` is its command line)::

    from planner.hil import Executive, ExecutiveConfig, Khepera, build_planner, scenario_starts

Modules: ``khepera`` (the serial driver), ``odometry`` (poses from wheel counters),
``known_map`` (what the IR bumper may ignore), ``motion`` (J profiles, the bumper's speed),
``executive`` (the plan-turn-drive loop), ``result`` (what a run did), ``factory`` (start
poses and the step planner from a scenario).
"""

from planner.hil.executive import Executive, ExecutiveConfig, ExecutiveError
from planner.hil.factory import build_planner, scenario_starts
from planner.hil.khepera import Khepera, KheperaError
from planner.hil.known_map import KnownMap
from planner.hil.odometry import Odometry
from planner.hil.result import ExecutionResult

__all__ = [
    "ExecutionResult",
    "Executive",
    "ExecutiveConfig",
    "ExecutiveError",
    "Khepera",
    "KheperaError",
    "KnownMap",
    "Odometry",
    "build_planner",
    "scenario_starts",
]
