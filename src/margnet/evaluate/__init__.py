"""Evaluation: metrics, double integration, trajectory errors, sweeps, figures, report.

Sub-modules are imported on demand (``from margnet.evaluate import metrics``) so
that importing the package pulls in neither dask nor matplotlib:

* :mod:`.metrics` -- Pearson r per axis X, Y, Z and overall A; baselines; mean +- sd.
* :mod:`.integration` -- trapezoidal double integration over seeded windows (Table 7, Fig. 10).
* :mod:`.trajectory` -- ATE / RTE as the ``evo`` package defines them; TUM files.
* :mod:`.sweep` -- Dask (or in-process) sweep runner with an on-disk JSON cache.
* :mod:`.figures` -- the paper's figures (matplotlib, Agg, PNG).
* :mod:`.report` -- markdown tables next to the paper's numbers; ``results.json``.
"""
