"""Running independent jobs in parallel: in this process, on a local process pool, or on
a Dask cluster (a ``LocalCluster`` or a running scheduler), with the same results from
each. Used by ``khsim sweep`` and ``khsim paper``; it knows nothing of what the jobs do.

* :mod:`~khsim.parallel.backends`: the ``--cluster`` / ``--jobs`` choice, ``open_backend``;
* :mod:`~khsim.parallel.pool`: the local process pool (a dead worker costs only its job);
* :mod:`~khsim.parallel.dask_backend`: Dask distributed (optional extra ``cluster``);
* :mod:`~khsim.parallel.outcome`: what a job's run came to (result, error, lost worker).
"""
