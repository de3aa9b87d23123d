"""Vibration calibration, one job a module; this module gathers their public names.

- :mod:`.frequencies`: the frequency-measurement table (SPEC §4), read and written.
- :mod:`.records`: one accelerometer record read and cleaned, its boom length.
- :mod:`.ringdown`: the damped sinusoid and its fit to one signal.
- :mod:`.record_fit`: one record's excitation, axis and window, then the ring-down fit.
- :mod:`.frequency_model`: the f_n(L) model fit and its adequacy against the noise.
"""

from __future__ import annotations

from .frequencies import FREQUENCY_COLUMNS, FREQUENCY_UNITS, read_frequencies, write_frequencies
from .frequency_model import (
    ADEQUACY_P, FrequencyModelFit, adequacy_summary, compare_models, fit_frequency_model, fit_length_models,
    frequency_adequacy, frequency_predictor, save_frequency_model,
)
from .record_fit import (
    Excitation, RecordFit, choose_axis, find_excitation, fit_record, frequency_table, parse_window, ringdown_end,
)
from .records import ACCEL_PREFIXES, VibrationRecord, length_from_name, read_record
from .ringdown import F_MAX_HZ, F_MIN_HZ, N_PARAMS, DampedSineFit, damped_sine, fit_damped_sine, mode_envelope, \
    spectrum_peak

__all__ = [
    "ACCEL_PREFIXES", "ADEQUACY_P", "DampedSineFit", "Excitation", "FREQUENCY_COLUMNS", "FREQUENCY_UNITS",
    "F_MAX_HZ", "F_MIN_HZ", "FrequencyModelFit", "N_PARAMS", "RecordFit", "VibrationRecord", "adequacy_summary",
    "choose_axis", "compare_models", "damped_sine", "find_excitation", "fit_damped_sine", "fit_frequency_model",
    "fit_length_models", "fit_record", "frequency_adequacy", "frequency_predictor", "frequency_table", "length_from_name",
    "mode_envelope", "parse_window", "read_frequencies", "read_record", "ringdown_end", "save_frequency_model", "spectrum_peak",
    "write_frequencies",
]
