"""Studies: sweeps, Latin hypercubes and multi-objective tuning on Dask (SPEC 12).

* :func:`load_study` / :func:`run_study` -- ``pneumpc study run STUDY.toml``;
* :func:`load_tune` / :func:`tune_study` -- ``pneumpc study tune TUNE.toml``;
* :mod:`pneumpc.studies.engine` -- execution on Dask distributed, run
  folders keyed by configuration fingerprint, resumption;
* :mod:`pneumpc.studies.reproduce` -- ``pneumpc reproduce``: every published
  experiment into its run folder, then the report (a reproduction is a study).

This layer sits above the experiments, the run folders and the report: it builds
:class:`~pneumpc.experiments.config.ExperimentConfig` objects and runs them;
nothing below imports it.
"""

from pneumpc.studies.spec import METRIC_COLUMNS, StudySpec, TuneSpec, expand, load_study, load_tune

__all__ = ["METRIC_COLUMNS", "StudySpec", "TuneSpec", "expand", "load_study", "load_tune",
           "run_study", "tune_study"]


def __getattr__(name: str):  # the runners import Dask: load them on first use
    if name == "run_study":
        from pneumpc.studies.run import run_study

        return run_study
    if name == "tune_study":
        from pneumpc.studies.tune import tune_study

        return tune_study
    raise AttributeError(name)
