"""IPSO-IGSA multi-robot step planning (Das et al. 2016), and its two clients.

The core (this package's modules) plans in the plane and knows neither serial links nor
the simulator: ``names`` (algorithms, variants), ``geometry``, ``visibility`` (the
visibility graph and cost-to-go), ``fitness``, ``kernels`` (the compiled hot loop),
``optimizers`` (the swarms), ``step_planner`` (one step for the whole team) and
``deadlock`` (its deadlock state machine). :mod:`planner.hil` drives Khepera IIs over
serial links with it; :mod:`planner.paper` reproduces the paper's experiments.
"""
