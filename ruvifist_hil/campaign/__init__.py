"""Campaigns: many offline runs of missions over currents, vehicle uncertainty, thruster faults,
supply voltage and controller parameters (``ruvifist-hil sweep``, docs/campaigns.md).

One module per responsibility:

* :mod:`.spec` - the campaign YAML, validated (a wrong key or value is one line naming it);
* :mod:`.cases` - the campaign expanded into cases (grid x Monte Carlo, seeded per case);
* :mod:`.setup` - one case's plant vehicle, controller, current and parameters;
* :mod:`.single` - one case flown step by step as ``ruvifist-hil run`` does (the reference,
  used by ``--rerun`` for the full outputs);
* :mod:`.batch` - many cases advanced together in one compiled call (the campaign's engine);
* :mod:`.rows` - a flown case as a row of the results table, and the success criterion;
* :mod:`.store` - the results directory: incremental Parquet parts, CSV, resume;
* :mod:`.engine` - Dask: a local cluster or an existing scheduler;
* :mod:`.progress` - the progress line;
* :mod:`.report` - PNG plots and one self-contained HTML page.
"""
