"""Compliant tasks in contact: tools on the flange, scenes (floor, ironing board, door), coverage.

The controller side (hybrid motion/force tasks) is :mod:`opspace.tasks.force`; this package holds
the plant side: tools (:mod:`.tools`), scenes with contact quality (:mod:`.scenes`), the wrist
sensor's non-idealities (:mod:`.sensing`), plant-side contact measurements (:mod:`.contact`),
the vacuum coverage map (:mod:`.coverage`) and working postures (:mod:`.posture`).
"""

__all__ = ["behaviors", "contact", "coverage", "door", "posture", "scenes", "sensing", "surface",
           "tools"]
