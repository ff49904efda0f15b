"""The 24-DOF humanoid's controller cycle (the ``humanoid`` scenario's four levels) as a ratio
to its Pinocchio floor: :func:`suite`."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from opspace import WholeBodyController
from opspace.behaviors.humanoid import SelfCollisionAvoidance
from opspace.bench import timeit
from opspace.model import RobotModel
from opspace.recipes import HUMANOID, humanoid_controller
from opspace.robots import humanoid as hm
from opspace.sim import Plant

__all__ = ["suite"]


def suite(number: int = 500, repeat: int = 5, hierarchy: str = "levels") -> dict:
    """Controller cycle of the humanoid vs the Pinocchio floor, measured in this run (one process,
    this thread's CPU time: :func:`opspace.bench.timeit`).

    ``floor``: ``pin.computeAllTerms`` + ``pin.computeMinverse`` on the humanoid's model;
    ``cycle``: :meth:`WholeBodyController.compute` of
    :func:`~opspace.recipes.humanoid_controller` (4 levels: hands 12-D, gaze 2-D, torso 2-D,
    posture 24-D) with the compiled kernel, at a state near the carrying posture with the
    self-collision potential active (elbows in); ``update``: its
    ``RobotData.update`` alone (A, A⁻¹, b + g: the kernel's floor) — the rest of the cycle is the
    tasks, behaviours and the hierarchy; ``cycle_reference``: the same controller on the numpy
    reference (a model built with the kernel off); ``plant_step``: one ``mj_step`` of the scene;
    ``loop``: cycle + step. Times in µs (median over ``repeat`` of the mean over ``number``
    calls); ``ratio_cycle_to_floor`` = cycle / floor, ``ratio_reference_to_floor`` =
    cycle_reference / floor; ``realtime_factor_estimate`` = 1 ms / loop.
    """
    from opspace import backend

    model = hm.humanoid24()
    pm = model.pin_model
    pd = pm.createData()
    rng = np.random.default_rng(0)
    q = np.array(hm.POSTURES["home"]) + rng.uniform(-0.05, 0.05, model.nq)
    q[model.dof_index("l_shoulder_roll")], q[model.dof_index("r_shoulder_roll")] = 0.05, -0.05
    v = rng.uniform(-0.3, 0.3, model.nv)  # elbows in: upper arms within d0 of the abdomen

    def controller(m: RobotModel) -> WholeBodyController:
        ctl, parts = humanoid_controller(m, hierarchy)
        for task, f in ((parts["left"], hm.LEFT_HAND), (parts["right"], hm.RIGHT_HAND)):
            x, R = m.frame_pose(q, f)
            task.set_target(x + np.array([0.03, 0.0, 0.02]), R)
        if hierarchy == "levels":
            parts["gaze"].set_target(point=hm.BOX_START)
        return ctl

    ctl = controller(model)
    with backend.use("reference"):
        ref = controller(hm.humanoid24())
    sca = SelfCollisionAvoidance(model, d0=HUMANOID["d0_self"], k=HUMANOID["k_self"])
    active = int(np.sum(sca.distances(model.create_data().update(q)) < sca.d0))

    def floor():
        pin.computeAllTerms(pm, pd, q, v)
        pin.computeMinverse(pm, pd, q)

    plant = Plant(hm.humanoid_scene(tuple(hm.BOX_START)))
    port = plant.port(model)
    plant.reset("home")
    tau = ctl.compute(q, v)

    def step():
        port.set_state(q, v)
        port.apply(tau)
        plant.step()

    def loop():
        port.set_state(q, v)
        port.apply(ctl.compute(q, v))
        plant.step()

    fns = (("floor", floor), ("cycle", lambda: ctl.compute(q, v)),
           ("update", lambda: ctl.data.update(q, v)),
           ("cycle_reference", lambda: ref.compute(q, v)), ("plant_step", step), ("loop", loop))
    res = {name: timeit(fn, number=number, repeat=repeat) * 1e6 for name, fn in fns}
    res["kernel"] = model.backend == "compiled"
    res["ratio_cycle_to_floor"] = res["cycle"] / res["floor"]
    res["ratio_reference_to_floor"] = res["cycle_reference"] / res["floor"]
    res["realtime_factor_estimate"] = 1e3 / res["loop"]
    res["levels"] = len(ctl.tasks)
    res["dof"] = model.nv
    res["self_collision_active_pairs"] = active
    return res
