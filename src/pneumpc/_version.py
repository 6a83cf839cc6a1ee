"""The package version: the single source (pyproject.toml reads it, ``[tool.setuptools.dynamic]``).

0.1.0 was the first wave, the ``rig-0.2`` reading names the second; this is the third (D-P11).
"""

__version__ = "0.3.0"
