"""Whole-body controller: a hierarchy of tasks → joint torques, within the torque limits.

Level 1 is the paper's operational-space controller,
``Γ = Jᵀ F + Nᵀ Γ_posture`` with ``F = Λ F* + μ + p`` (Khatib 1987, eqs. 3–9).
Lower levels are controlled in their own operational space through the null space of the levels
above (Sentis & Khatib 2005). With ``N_0 = I`` and ``a_0 = −A⁻¹ (b + g)`` (the acceleration with
no command), for each level k with task ``(J_k, J̇_k q̇, F*_k)``:

- ``J_{k|p} = J_k N_{k−1}``,  ``Λ_{k|p} = (J_{k|p} A⁻¹ J_{k|p}ᵀ)⁺`` (singularity-robust),
- ``F_k = Λ_{k|p} (F*_k − J_k a_{k−1} − J̇_k q̇)``,  ``Γ += J_{k|p}ᵀ F_k``,
- ``a_k = a_{k−1} + A⁻¹ J_{k|p}ᵀ F_k``,  ``N_k = N_{k−1} − J̄_{k|p} J_{k|p}``,

and finally ``Γ += N_Kᵀ (b + g)`` holds whatever no task controls. At level 1,
``F_1 = Λ F* + μ + p`` exactly. Each level's torques give no acceleration in the levels above
(``J_i A⁻¹ J_{k|p}ᵀ = 0`` for i < k: dynamic consistency at every priority level).

A joint-space level (``J_k = I``, a posture) realises only the part of its desired acceleration
that the null space leaves, ``N_{k−1} x`` with ``x = F*_k − a_{k−1} − J̇_k q̇`` (else torques the
levels above own, e.g. damping of a base they move, would leak into them). Its torque is
``Γ_k = N_{k−1}ᵀ Λ_{k|p} N_{k−1} x = N_{k−1}ᵀ A N_{k−1} x``: both lie in ``range(N_{k−1}ᵀ)`` and give
the acceleration ``N_{k−1} x`` (``A⁻¹ N_{k−1}ᵀ = N_{k−1} A⁻¹``, ``N_{k−1}² = N_{k−1}``), and such a
torque is unique. (The two agree while every non-zero eigenvalue of the unit-free
``N A⁻¹ Nᵀ`` passes ``rcond``; they are bounded below by the smallest eigenvalue of the
unit-free ``A⁻¹``, so this holds for every model whose ``diag(A⁻¹)^(-½) A⁻¹ diag(A⁻¹)^(-½)`` is
better conditioned than ``rcond``, tested in ``tests/test_control.py``.) So no inverse is needed:
``a_k = a_{k−1} + N_{k−1} x``, ``N_k = 0``, its rank is that of ``N_{k−1}``, and it has no force
hook.

With ``posture_mode="projected"`` a final :class:`~opspace.tasks.PostureTask` is instead applied as
the paper's eq. (8): ``Γ += N_{K−1}ᵀ (Γ_posture + b + g)``, ``Γ_posture = −∇V − D q̇``.

The controller sees only ``q``, ``q̇`` and sensor readings, like a real robot's.

With the compiled backend (the model's, :mod:`opspace.backend`) the same recursion runs in one
kernel call per cycle on a plan of the hierarchy, built from the tasks' compiled forms
(``task.compiled(data)``; a task without one runs its own ``compute`` from the cycle) and rebuilt
when a task list changes (see ``docs/architecture.md``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import numpy as np

from opspace import backend
from opspace._validate import all_finite, number
from opspace.dynamics import DEFAULT_RCOND, inverse_inertia_robust
from opspace.errors import ConfigError, StateError
from opspace.model import RobotModel
from opspace.tasks.base import Task, compiled_form
from opspace.tasks.posture import PostureTask
from opspace.tasks.stack import TaskStack


@dataclass
class LevelInfo:
    """What happened at one priority level in the last cycle (for logs and tests)."""

    name: str
    rank: int  # task directions controlled at this level
    dim: int


class WholeBodyController:
    """Task hierarchy → torques. ``tasks[0]`` has the highest priority.

    Parameters
    ----------
    model: the controller's own model (Pinocchio), never the plant's.
    tasks: ordered tasks; a :class:`PostureTask` (if any) should come last.
    posture_mode: ``"priority"`` (posture in its own operational space through ``N``) or
        ``"projected"`` (paper's eq. 8, ``Nᵀ Γ_posture``).
    tau_limit: (nv,) torque/force limits (N·m, N); defaults to the model's actuator limits.
    rcond: singularity threshold passed to :func:`opspace.dynamics.inverse_inertia_robust`.
    """

    def __init__(self, model: RobotModel, tasks: list[Task], *, posture_mode: str = "priority",
                 tau_limit: np.ndarray | None = None, rcond: float = DEFAULT_RCOND):
        if not tasks:
            raise ConfigError("WholeBodyController needs at least one task")
        if posture_mode not in ("priority", "projected"):
            raise ConfigError(f"posture_mode must be 'priority' or 'projected', got {posture_mode!r}")
        self.model = model
        self.data = model.create_data()
        self._tasks = list(tasks)
        self.posture_mode = posture_mode
        lim = model.limits.tau if tau_limit is None else np.asarray(tau_limit, dtype=float)
        if lim.shape != (model.nv,) or np.any(~(lim > 0)):
            raise ConfigError(f"tau_limit must be (nv,)={model.nv} positive values, got {lim}")
        self.tau_limit = lim
        self.rcond = number(rcond, "WholeBodyController: rcond", 0.0, 1.0, lo_open=True,
                            hi_open=True)
        self.levels: list[LevelInfo] = []
        self.saturated = False  # True when the last command was clipped to the torque limits
        self.tau_unclipped = np.zeros(model.nv)
        self._I = np.eye(model.nv)
        self._plan = None  # the compiled backend's plan of the hierarchy
        self._held_tasks: list = []  # the tasks whose unset targets were held (hold())
        #: With the compiled backend, per level what the kernel evaluates: the parts of a task
        #: level or the behaviours of a posture, each a compiled form (a spec) or the callable of
        #: one that runs its own code. None until the first compiled cycle.
        self.compiled_forms: list[list] | None = None
        self._plan_levels = None  # (ranks, dims) behind self.levels

    @property
    def tasks(self) -> list[Task]:
        """The hierarchy, highest priority first: a list the controller keeps (change it in place;
        assigning replaces its contents)."""
        return self._tasks

    @tasks.setter
    def tasks(self, tasks) -> None:
        if not tasks:
            raise ConfigError("WholeBodyController needs at least one task")
        self._tasks[:] = list(tasks)

    def compute(self, q, v, sensors: dict | None = None) -> np.ndarray:
        """Joint torques (nv,) for state ``(q, q̇)`` and sensor readings; finite, within limits."""
        data = self.data.update(q, v)
        if self._held_tasks != self._tasks:  # identity per element: a task new to the list
            self._hold_targets(data)
        if data.kernel is not None:
            tau = self._compute_compiled(data, sensors)
        else:
            tau = self._compute_reference(data, sensors)
        if not all_finite(tau):  # a finite state so large its dynamics overflow (v ~ 1e200)
            raise StateError(f"state beyond physical plausibility: max |q| = "
                             f"{np.abs(data.q).max():.3g}, max |v| = {np.abs(data.v).max():.3g} "
                             f"give non-finite torques")
        return tau

    def _hold_targets(self, data) -> None:
        """Before a task's first cycle, a task whose target was never set holds the current
        value (:meth:`~opspace.tasks.base.Task.hold`)."""
        for task in self._tasks:
            hold = getattr(task, "hold", None)
            if hold is not None and not any(task is t for t in self._held_tasks):
                hold(data)
        self._held_tasks = list(self._tasks)

    def _compute_reference(self, data, sensors) -> np.ndarray:
        """:meth:`compute` after ``data.update`` with the reference backend: the recursion."""
        Minv, nle = data.Minv, data.nle
        nv = self.model.nv
        Gamma = np.zeros(nv)
        N = self._I  # N_{k-1}; identity at the first level
        acc = -(Minv @ nle)  # a_{k-1} = A⁻¹ (Γ_prev − b − g)
        self.levels = []
        last = len(self.tasks) - 1
        free = nv  # rank of N_{k-1}
        for k, task in enumerate(self.tasks):
            J, Jdot_v, F_star = task.compute(data)
            if (k == last and k > 0 and self.posture_mode == "projected"
                    and isinstance(task, PostureTask)):
                Gamma += N.T @ (task.torque + nle)
                N = None
                self.levels.append(LevelInfo(task.name, nv, nv))
                break
            if J.shape == self._I.shape and np.array_equal(J, self._I):  # joint-space level
                x = N @ (F_star - acc - Jdot_v)  # the acceleration it realises, N_{k−1} x
                Gamma += N.T @ (data.M @ x)
                acc = acc + x
                N = np.zeros((nv, nv))
                self.levels.append(LevelInfo(task.name, free, nv))
                free = 0
                continue
            if k == 0:
                Jp, scale = J, None
            else:  # J_{k|p}; singularity test in the task's own (unprojected) units
                Jp, scale = J @ N, np.einsum("ij,jk,ik->i", J, Minv, J)
            JpMinv = Jp @ Minv
            Lambda_inv = JpMinv @ Jp.T
            Lambda, rank, _ = inverse_inertia_robust(0.5 * (Lambda_inv + Lambda_inv.T),
                                                     self.rcond, scale)
            F = Lambda @ (F_star - J @ acc - Jdot_v)
            F = self.blend_force(task, F, Lambda, sensors)
            tau_k = Jp.T @ F
            Gamma += tau_k
            acc = acc + Minv @ tau_k
            N = N - (JpMinv.T @ Lambda) @ Jp
            free -= rank
            self.levels.append(LevelInfo(task.name, rank, J.shape[0]))
        if N is not None:
            Gamma += N.T @ nle
        self.tau_unclipped = Gamma
        if not np.all(np.isfinite(Gamma)):  # cannot happen with finite inputs; never pass it on
            Gamma = nle.copy()
        tau = np.clip(Gamma, -self.tau_limit, self.tau_limit)
        self.saturated = bool(np.any(tau != Gamma))
        return tau

    @staticmethod
    def blend_force(task: Task, F: np.ndarray, Lambda: np.ndarray, sensors) -> np.ndarray:
        """The level's force ``F`` (N, N·m) mixed with force control: the task's own
        ``blend_force(F, Lambda, sensors)`` if it has one (unified motion/force), else ``F``. A
        controller subclass may redefine it (it then runs from the compiled cycle too)."""
        blend = getattr(task, "blend_force", None)
        return F if blend is None else blend(F, Lambda, sensors)

    # ------------------------------------------------------------------ compiled backend
    def _compute_compiled(self, data, sensors) -> np.ndarray:
        """:meth:`compute` after ``data.update`` with the compiled backend: one kernel call on
        the plan (made on the first cycle and again when a task list changed). Sets ``levels``,
        ``tau_unclipped`` and ``saturated`` as the reference does."""
        projected = self.posture_mode == "projected"
        out = None
        if self._plan is not None:
            out = data.kernel.cycle(self._plan, sensors, self.rcond, self.tau_limit, projected)
        if out is None:  # no plan yet, or a task list changed
            self._plan, self._plan_levels = self._compiled_plan(data), None
            out = data.kernel.cycle(self._plan, sensors, self.rcond, self.tau_limit, projected)
        tau, Gamma, ranks, dims, saturated = out
        if self._plan_levels != (ranks, dims):  # LevelInfo objects only when they change
            self._plan_levels = (ranks, dims)
            self.levels = [LevelInfo(t.name, r, m) for t, r, m in zip(self.tasks, ranks, dims,
                                                                       strict=True)]
        self.tau_unclipped = Gamma
        self.saturated = saturated
        return tau

    def _compiled_plan(self, data):
        """The kernel's plan of the hierarchy: per level the task's compiled form (a part, a
        stack's parts or a posture) or its own ``compute`` bound to ``data``, and its force hook;
        watching the task lists it was made from."""
        spec = backend.spec
        custom = type(self).blend_force is not WholeBodyController.blend_force
        levels, watch, forms = [], [self.tasks], []
        for task in self.tasks:
            if isinstance(task, TaskStack):
                watch.append(task.tasks)
            elif isinstance(task, PostureTask):
                watch.append(task.behaviors)
            form = compiled_form(task, data)
            if isinstance(form, spec.PostureSpec):
                levels.append(form)
                forms.append(form.behaviours)
                continue
            if custom:
                hook = partial(self.blend_force, task)
            elif getattr(form, "blends_force", False):  # its compiled form mixes force control
                hook = form
            else:
                hook = getattr(task, "blend_force", None)
            parts = form if isinstance(form, list) else [partial(task.compute, data)] \
                if form is None else [form]
            levels.append(spec.TaskLevel(parts, hook))
            forms.append(parts)
        self.compiled_forms = forms
        return spec.Plan(self.model.kernel_model, levels, watch, ConfigError)
