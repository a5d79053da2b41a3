"""Calibration: fit a mover and stator description to what a real machine did.

``read_load_cell`` and ``read_flight_log`` turn records into ``Observations`` (the wrench known
currents produced at known poses); ``calibrate`` fits the machine's tolerances to them and returns
the calibrated mover and stator, ordinary descriptions that load wherever a preset name does.
"""
from .fit import DEFAULT_GROUPS, GROUPS, Calibration, CalibrationError, calibrate, parse_groups
from .records import Observations, RecordError, combine, read_flight_log, read_load_cell, write_load_cell

__all__ = ["calibrate", "Calibration", "CalibrationError", "GROUPS", "DEFAULT_GROUPS", "Observations", "parse_groups",
           "RecordError", "combine", "read_flight_log", "read_load_cell", "write_load_cell"]
