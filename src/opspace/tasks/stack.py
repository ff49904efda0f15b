"""Several tasks as one priority level: the stacked Jacobian ``J = [J_1; J_2; …]``."""

from __future__ import annotations

from functools import partial

import numpy as np

from opspace import backend
from opspace.errors import ConfigError
from opspace.model import RobotData
from opspace.tasks.base import Task, compiled_form


class TaskStack(Task):
    """Tasks controlled together as ONE priority level (e.g. both hands).

    ``J = [J_1; …; J_n]``, ``J̇ q̇`` and ``F*`` stacked likewise: one ``Λ = (J A⁻¹ Jᵀ)⁻¹``
    couples the tasks dynamically (none has priority over another). ``error`` is the stacked
    errors of the tasks. ``tasks`` is a list the stack keeps (change it in place; assigning
    replaces its contents).
    """

    def __init__(self, tasks: list[Task], name: str = "stack"):
        if not tasks:
            raise ConfigError("TaskStack needs at least one task")
        self._tasks = list(tasks)
        self.name = name
        self.dim = int(sum(t.dim for t in self.tasks))

    @property
    def tasks(self) -> list[Task]:
        return self._tasks

    @tasks.setter
    def tasks(self, tasks) -> None:
        self._tasks[:] = list(tasks)

    @property
    def error(self) -> np.ndarray:
        """The tasks' errors, stacked (after their evaluation)."""
        return np.concatenate([np.atleast_1d(t.error) for t in self.tasks])

    def hold(self, data: RobotData) -> None:
        for t in self.tasks:
            t.hold(data)

    def compute(self, data: RobotData):
        parts = [t.compute(data) for t in self.tasks]
        return (np.vstack([p[0] for p in parts]), np.concatenate([p[1] for p in parts]),
                np.concatenate([p[2] for p in parts]))

    def compiled(self, data: RobotData) -> list:
        """The parts of the level: each task's compiled form (a stack's, flattened) or its own
        ``compute`` bound to ``data``."""
        parts = []
        for t in self.tasks:
            form = compiled_form(t, data)
            if isinstance(form, list):
                parts.extend(form)
            elif isinstance(form, backend.spec.TaskSpec):
                parts.append(form)
            else:  # none, or not a part of a level (a posture)
                parts.append(partial(t.compute, data))
        return parts
