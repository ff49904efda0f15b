"""Gymnasium environments on the scenario sessions, with an operational-space action space.

Importing :mod:`opspace.envs` registers them (``gymnasium.make("opspace/Reach-v0")``):

- ``opspace/Reach-v0`` (:class:`~opspace.envs.reach.ReachEnv`): effector target displacements
  (m) to reach a goal beyond the arm's reach.
- ``opspace/Vacuum-v0`` (:class:`~opspace.envs.vacuum.VacuumEnv`): nozzle displacements in the
  floor plane (m) and the desired normal force (N) to vacuum a floor area.
- ``opspace/Avoid-v0`` (:class:`~opspace.envs.avoid.AvoidEnv`): offsets of the base reference
  from the plan (m) to keep clear of a crossing platform.

Each action is executed by the whole-body controller at 1 kHz (the session's servo rate), with
the posture behaviours in the dynamically consistent null space, for ``1 / policy_hz`` s
(default 20 Hz: 50 servo steps per environment step).  Rewards, termination and observations:
each class's docstring.
"""

from __future__ import annotations

import gymnasium as gym

from opspace.envs.avoid import AvoidEnv
from opspace.envs.reach import ReachEnv
from opspace.envs.vacuum import VacuumEnv

__all__ = ["AvoidEnv", "ReachEnv", "VacuumEnv", "ENV_IDS"]

ENV_IDS = {"opspace/Reach-v0": "opspace.envs.reach:ReachEnv",
           "opspace/Vacuum-v0": "opspace.envs.vacuum:VacuumEnv",
           "opspace/Avoid-v0": "opspace.envs.avoid:AvoidEnv"}

for _id, _entry in ENV_IDS.items():
    if _id not in gym.registry:
        gym.register(id=_id, entry_point=_entry, disable_env_checker=False)
