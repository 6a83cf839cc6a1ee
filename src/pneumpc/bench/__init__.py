"""Solver benchmarks (DESIGN 2, 4): the CasADi/Bonmin MINLP transcription (:mod:`.minlp`).

Nothing here shapes a run's result; the controller never imports it.
"""
