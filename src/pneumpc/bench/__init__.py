"""Solver benchmarks (SPEC 5.4; DESIGN 2, 4): :mod:`~pneumpc.bench.solve_time` is what
``pneumpc bench`` runs; :mod:`~pneumpc.bench.minlp` is the CasADi/Bonmin MINLP transcription.
Nothing here shapes a run's result (it is outside the run fingerprint); the controller never
imports it.
"""
