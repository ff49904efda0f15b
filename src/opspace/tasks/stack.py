"""Several tasks as one priority level: the stacked Jacobian ``J = [J_1; J_2; …]``."""

from __future__ import annotations

import numpy as np

from opspace.errors import ConfigError
from opspace.model import RobotData
from opspace.tasks.base import Task


class TaskStack(Task):
    """Tasks controlled together as ONE priority level (e.g. both hands).

    ``J = [J_1; …; J_n]``, ``J̇ q̇`` and ``F*`` stacked likewise: one ``Λ = (J A⁻¹ Jᵀ)⁻¹``
    couples the tasks dynamically (none has priority over another). ``error`` is the stacked
    errors of the tasks.
    """

    def __init__(self, tasks: list[Task], name: str = "stack"):
        if not tasks:
            raise ConfigError("TaskStack needs at least one task")
        self.tasks = list(tasks)
        self.name = name
        self.dim = int(sum(t.dim for t in self.tasks))
        self.error = np.zeros(self.dim)

    def compute(self, data: RobotData):
        parts = [t.compute(data) for t in self.tasks]
        self.error = np.concatenate([np.atleast_1d(t.error) for t in self.tasks])
        return (np.vstack([p[0] for p in parts]), np.concatenate([p[1] for p in parts]),
                np.concatenate([p[2] for p in parts]))
