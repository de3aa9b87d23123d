"""The simulated robot (backend ``sim``): a truth-file-driven plant behind ``RobotDriver``.

``truth`` (boom models + plant parameters) → ``plant`` (B robots in lockstep, compiled
step) → ``robot.SimRobot`` (the driver the trial loop talks to, as it does to hardware).
The names below are imported on first use (``longreach._lazy``): ``sim.dynamics`` alone
compiles nothing.
"""

from ..._lazy import lazy_exports

__all__ = ["Plant", "SimRobot", "DEFAULT_Q", "DEFAULT_STANDOFF_M", "board_in_front", "DEFAULT_TRUTH_FILE",
           "PlantParams", "Truth", "load_truth"]
__getattr__, __dir__ = lazy_exports(__name__, {
    "Plant": ".plant",
    **dict.fromkeys(["DEFAULT_Q", "DEFAULT_STANDOFF_M", "SimRobot", "board_in_front"], ".robot"),
    **dict.fromkeys(["DEFAULT_TRUTH_FILE", "PlantParams", "Truth", "load_truth"], ".truth"),
})
