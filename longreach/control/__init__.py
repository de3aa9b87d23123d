"""The control core (paper §IV): joint velocity control, the boom's PI loop, task-space
P + feed-forward through the deflection-corrected Jacobian, AprilTag pose fusion with a
SLERP filter, and the trial loop that drives any ``RobotDriver``."""

from .joint import BoomPI, JointVelocityControl
from .pose import PoseFilter, fuse_tags
from .reference import BatchPath, board_frame, densify, plan_square, solve_ik, square_points
from .task import ControlGains, resolved_rates, task_twist
from .trial import TrialPlan, TrialResult, TrialTiming, run_trials

__all__ = ["BoomPI", "JointVelocityControl", "PoseFilter", "fuse_tags",
           "BatchPath", "board_frame", "densify", "plan_square", "solve_ik", "square_points",
           "ControlGains", "resolved_rates", "task_twist", "TrialPlan", "TrialResult", "TrialTiming", "run_trials"]
