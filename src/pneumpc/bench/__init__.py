"""Solver benchmarks (SPEC 5.4; DESIGN 2): :mod:`~pneumpc.bench.solve_time` is what
``pneumpc bench`` runs. Nothing here shapes a run's result (it is outside the run fingerprint).
"""
