"""The reproduction report (SPEC 6, 7, 11, 14; DESIGN 2).

* :mod:`~pneumpc.report.doc` -- ``Doc`` and ``Table`` blocks, Markdown and
  self-contained HTML rendering, the number format of a cell;
* :mod:`~pneumpc.report.tables` -- loading run folders and the metric tables;
* :mod:`~pneumpc.report.comparison` -- the controller comparison (SPEC 14);
* :mod:`~pneumpc.report.fidelity` -- the literal reading and the fidelity to the rig (SPEC 11);
* :mod:`~pneumpc.report.build` -- ``build_report``, the assembler of the sections.

The sections import :mod:`~pneumpc.report.doc` and :mod:`~pneumpc.report.tables`;
only the assembler imports the sections, so there is no import circle.
"""
