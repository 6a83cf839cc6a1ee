"""Run folders: the one writer of a run's record (SPEC 6, 7, 10.2, 10.3; DESIGN 2).

* :mod:`~pneumpc.runs.records` -- the run folder: ``status.json`` written
  first and kept current, the time series appended as the run goes
  (``RunRecorder``), checks before anything is simulated;
* :mod:`~pneumpc.runs.runner` -- ``run_experiment``: one experiment into one
  run folder (``metrics.json``, ``timeseries.parquet``, the test figure);
* :mod:`~pneumpc.runs.figures` -- the test figure and the cumulative-energy plot.

Above :mod:`pneumpc.experiments` (what a run is) and below
:mod:`pneumpc.report` and :mod:`pneumpc.studies` (which read and start runs).
"""
