"""``khsim sweep``: experiment grids on one machine or a Dask cluster, resumable.

One job per module:

* :mod:`~khsim.sweep.spec`: the sweep file (TOML): loading and validation;
* :mod:`~khsim.sweep.grid`: expansion into runs (cell × seed), run keys, fingerprints;
* :mod:`~khsim.sweep.adapter`: the only module that calls into ``planner``: one run;
* :mod:`~khsim.sweep.task`: what a worker executes (timing, worker id, errors as rows);
* where runs execute (in-process, local process pool, Dask, with retries of lost runs)
  is :mod:`khsim.parallel`, shared with ``khsim paper``;
* :mod:`~khsim.sweep.manifest`: the resume log of finished runs and the sweep's identity;
* :mod:`~khsim.sweep.results`: the results table (CSV, Parquet);
* :mod:`~khsim.sweep.report`: per-cell aggregates (summary.json, report.md);
* :mod:`~khsim.sweep.progress`: progress bar with ETA or JSON lines;
* :mod:`~khsim.sweep.engine`: the whole sweep, tying the above together.

See docs/sweep.md.
"""
