"""longreach: calibrate, run, evaluate and explain long-reach deployable-boom manipulators.

Layers (data flows one way; docs/architecture.md): ``kinematics`` → ``physics`` (boom
model + effects) → ``calibration`` → ``drivers`` (sim and hardware behind one interface)
→ ``control`` → ``experiments`` (grid, tube, map, speed, routing) → ``analysis``
(compare, diagnose) → ``cli``.

Importing ``longreach`` is cheap: ``effect`` and ``Param`` (the user's entry point for new
effects) are imported from ``physics.effects`` when first used.
"""

from ._lazy import lazy_exports

__version__ = "0.1.0"

__all__ = ["effect", "Param", "__version__"]

# the user's entry point for new effects, and the Python API (longreach.api, longreach.results):
# imported on first use, so `import longreach` stays cheap and never imports matplotlib
_API = ("calibrate_ei", "diagnose", "fit_vibration", "grid_spec", "run_grid", "tube_report", "pick_speed", "load_robot",
        "start_model", "read_measurements")
_RESULTS = ("CalibrationResult", "DiagnosisResult", "VibrationResult", "GridResult", "TubeResult", "SpeedResult")
__all__ += [*_API, *_RESULTS]
__getattr__, __dir__ = lazy_exports(__name__, {"effect": ".physics.effects", "Param": ".physics.effects",
                                               **dict.fromkeys(_API, ".api"), **dict.fromkeys(_RESULTS, ".results")})
