"""The HIL client: plan with :mod:`planner` and drive Khepera IIs over their serial links.

Real robots on ``/dev/ttyUSB*`` and the emulator's ptys look the same from here: nothing in
this package knows the simulator (``khsim drive`` is its command line).
"""
