"""longreach: calibrate, run, evaluate and explain long-reach deployable-boom manipulators.

Layers (data flows one way): ``kinematics`` → ``physics`` (boom model + effects) →
``calibration`` → ``drivers`` (sim and hardware behind one interface) → ``control`` →
``experiments`` (grid, tube, map, speed, routing) → ``analysis`` (compare, diagnose)
→ ``cli``.
"""

__version__ = "0.1.0"

from .physics.effects import Param, effect  # noqa: E402  the user's entry point for new effects

__all__ = ["effect", "Param", "__version__"]

# ---- the Python API (longreach.api, longreach.results), imported on first use: `import longreach`
# stays cheap and never imports matplotlib (PEP 562 module __getattr__)
_API = ("calibrate_ei", "diagnose", "fit_vibration", "grid_spec", "run_grid", "tube_report", "pick_speed", "load_robot",
        "start_model", "read_measurements")
_RESULTS = ("CalibrationResult", "DiagnosisResult", "VibrationResult", "GridResult", "TubeResult", "SpeedResult")
__all__ += [*_API, *_RESULTS]


def __getattr__(name: str):
    if name in _API or name in _RESULTS:
        import importlib

        value = getattr(importlib.import_module(".api" if name in _API else ".results", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'longreach' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
