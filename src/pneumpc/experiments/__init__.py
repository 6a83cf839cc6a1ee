"""The published experiments: setpoints, registry, metrics, runs and the report (SPEC 6, 7)."""
