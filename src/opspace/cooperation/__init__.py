"""Cooperation between several robots: the augmented object (closed-chain
dynamics at the load's operational point), the virtual linkage (internal forces), the
centralized controller, the decentralized robot agents and the message bus between robots
(in-process, deterministic; or Zenoh, one process per robot).

=====================================  ===========================================================
``VirtualLinkage``                      ``G``, ``G⁻¹``: grasp wrenches ↔ resultant + internal forces
``AugmentedObject``, ``RigidLoad``      ``Λ_⊕ = Λ_L + Σ Λ_i``, ``μ_⊕``, ``p_⊕``, ``F_⊕ = Σ F_i``
``ObjectTask``, ``LoadShare``           one robot's level-1 task at the load; the G⁻¹ split
``CentralizedController``               one controller for the team (fixed-base PUMA reference)
``RobotAgent``                          one robot's decentralized controller (Khatib et al. 1996)
``InProcessBus``, ``ChannelModel``      the bus: rate / latency / jitter / loss from the seed
``ZenohTeam`` (zenoh_bus)               each robot controller in its own process, lockstep
``Mission``, ``CarryGains``             what the team is told
``carry_scene``, ``Grippers``           the plant: load, weld grasps, wrist sensors
=====================================  ===========================================================
"""

from opspace.cooperation.augmented import AugmentedDynamics, AugmentedObject, RigidLoad
from opspace.cooperation.bus import ChannelModel, InProcessBus, MalformedMessage, ObjectMsg
from opspace.cooperation.centralized import CentralizedController
from opspace.cooperation.decentralized import RobotAgent
from opspace.cooperation.grasp import GraspFrame, LoadShare, ObjectTask
from opspace.cooperation.mission import CarryGains, Mission
from opspace.cooperation.reference import Admittance, WaypointPath
from opspace.cooperation.scene import CarryScene, Grippers, carry_scene
from opspace.cooperation.virtual_linkage import VirtualLinkage

__all__ = ["VirtualLinkage", "AugmentedObject", "AugmentedDynamics", "RigidLoad",
           "ObjectTask", "GraspFrame", "LoadShare", "CentralizedController", "RobotAgent",
           "InProcessBus", "ChannelModel", "ObjectMsg", "MalformedMessage", "Mission",
           "CarryGains", "Admittance", "WaypointPath", "CarryScene", "Grippers", "carry_scene"]
