"""Tasks: each a small class that gives the controller ``(J, J̇ q̇, F*)`` for one priority level."""

from opspace.tasks.base import Task
from opspace.tasks.force import ContactDetector, ForceTask, HybridTask, WristForceSensor
from opspace.tasks.frame import OrientationTask, PoseTask, PositionTask
from opspace.tasks.pointing import PointingTask
from opspace.tasks.posture import PostureTask
from opspace.tasks.stack import TaskStack

__all__ = ["Task", "PositionTask", "OrientationTask", "PoseTask", "PointingTask", "TaskStack",
           "PostureTask", "HybridTask", "ForceTask", "ContactDetector", "WristForceSensor"]
