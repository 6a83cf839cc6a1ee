"""The published experiments: setpoints, registry, metrics, runs and the report (SPEC 6, 7).

* :mod:`~pneumpc.experiments.trajectory` -- the setpoint of SPEC 6.1, its
  moves, dwells and SSE windows;
* :mod:`~pneumpc.experiments.registry` -- PTest1..6, VTest1..6, DPC-long,
  VC-long and the long-horizon variants, by name (``get_experiment``);
* :mod:`~pneumpc.experiments.config` -- ``ExperimentConfig`` and its
  ``--set KEY=VALUE`` / TOML overrides;
* :mod:`~pneumpc.experiments.metrics` -- every metric of SPEC 7
  (``compute_metrics`` gives metrics.json, SPEC 10.3);
* :mod:`~pneumpc.experiments.runner` -- ``run_experiment``: one run folder,
  written incrementally (:mod:`~pneumpc.experiments.records`);
* :mod:`~pneumpc.experiments.reproduce` -- all experiments in parallel, then
  :mod:`~pneumpc.experiments.report` (Markdown, self-contained HTML, CSV).

See ``docs/experiments.md`` for the exact metric rules and thresholds.
"""
