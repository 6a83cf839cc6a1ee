"""Fault detection and diagnosis (SPEC 20): residuals of the controller's model, decision tests
with thresholds from fault-free runs, isolation and reactions. Layer: above control, below the
loop (tests/test_layering.py)."""

from pneumpc.diagnosis.detector import (
    ACTIONS, DEFAULT_REACTIONS, Alarm, FaultDetector, isolate, parse_reactions, replay_alarms,
    replay_residuals, score_detection,
)
from pneumpc.diagnosis.residuals import CHANNELS, UNITS, ResidualGenerator
from pneumpc.diagnosis.calibration import calibrate
from pneumpc.diagnosis.thresholds import Thresholds, load_thresholds

__all__ = ["ACTIONS", "DEFAULT_REACTIONS", "Alarm", "FaultDetector", "isolate", "parse_reactions",
           "replay_alarms", "replay_residuals", "score_detection", "CHANNELS", "UNITS", "ResidualGenerator",
           "Thresholds", "calibrate", "load_thresholds"]
