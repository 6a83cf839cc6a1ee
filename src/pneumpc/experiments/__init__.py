"""What an experiment is: its definition and how a run of it is scored (SPEC 6, 7; DESIGN 2).

* :mod:`~pneumpc.experiments.trajectory` -- the setpoint of SPEC 6.1, its
  moves, dwells and SSE windows;
* :mod:`~pneumpc.experiments.profile` -- user setpoint trajectories (CSV or
  TOML files, SPEC 17.1): their setpoint, dwells, moves and checks;
* :mod:`~pneumpc.experiments.registry` -- PTest1..6, VTest1..6, DPC-long,
  VC-long and the long-horizon variants, by name (``get_experiment``);
* :mod:`~pneumpc.experiments.config` -- ``ExperimentConfig``, its
  ``--set KEY=VALUE`` / TOML overrides and ``apply_variant``;
* :mod:`~pneumpc.experiments.variants` -- the readings of the source (data only);
* :mod:`~pneumpc.experiments.build` -- plant, controller and closed loop of a configuration;
* :mod:`~pneumpc.experiments.metrics` -- every metric of SPEC 7
  (``compute_metrics`` gives metrics.json, SPEC 10.3);
* :mod:`~pneumpc.experiments.fidelity` -- the rig's published facts and their score (SPEC 11);
* :mod:`~pneumpc.experiments.fingerprint` -- the run fingerprint and the source it hashes.

Run folders are written by :mod:`pneumpc.runs`, the report by :mod:`pneumpc.report`,
a reproduction (all experiments, then the report) is a study,
:mod:`pneumpc.studies.reproduce`; solver benchmarks are in :mod:`pneumpc.bench`.
See ``docs/experiments.md`` for the exact metric rules and thresholds.
"""
