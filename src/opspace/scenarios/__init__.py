"""The paper's demonstrations, one module each. ``SCENARIOS`` maps a name to its module.

Each scenario module defines ``NAME``, ``DESCRIPTION`` (one paragraph), ``DURATION`` (s),
``KEY_METRICS`` (the keys of its metrics that its card in ``runs/index.html`` shows, in that
order: ``finish_run`` writes them into ``meta.json``), ``OPTIONS``
(``-o key=value`` schema: ``key → _validate.Num(...) | OneOf(...) | str``, checked before a run),
``session(cfg: RunConfig)`` — the scenario as a :class:`~opspace.session.Session` (``step``,
``record``, ``metrics``, ``dt``; its ``steps`` the default number of steps of ``cfg``'s
duration) — and ``run(cfg: RunConfig) -> dict``, which drives that session to its end with
:func:`~opspace.session.servo_loop`, writes the standard run folder (``finish_run``) and returns
its metrics.  (``iron`` and the cooperation scenarios run several sessions — base free and
locked; the variants — and their ``session`` is the headline one.)
"""

from __future__ import annotations

import importlib
import importlib.util
from types import ModuleType

from opspace._validate import options
from opspace.errors import ConfigError
from opspace.scenarios._run import RunConfig, mark_ended, start_run_folder
from opspace.session import Session, interruptible

#: name → module path; modules are imported on use so `opspace list` stays fast.
_MODULES = {
    "reach": "opspace.scenarios.reach",  # mobility + manipulation (macro/mini)
    "avoid": "opspace.scenarios.avoid",  # elastic strip: the other platform crosses
    "avoid-person": "opspace.scenarios.avoid_person",  # elastic strip: a walking person
    "avoid-many": "opspace.scenarios.avoid_many",  # elastic strip: ≥ 10 moving obstacles
    "carry": "opspace.scenarios.carry",  # two platforms carry a load (cooperation)
    "carry-3": "opspace.scenarios.carry3",  # three platforms
    "guided": "opspace.scenarios.guided",  # a person leads the load
    "vacuum": "opspace.scenarios.vacuum",  # compliant motion: floor, 20 N
    "iron": "opspace.scenarios.iron",  # compliant motion: ironing board, 30 N
    "door": "opspace.scenarios.door",  # compliant motion along a door's circle
    "humanoid": "opspace.scenarios.humanoid",  # 24-DOF humanoid, posture behaviours
}


def names() -> list[str]:
    """The scenarios installed (in the paper's order)."""
    return [n for n, mod in _MODULES.items() if importlib.util.find_spec(mod) is not None]


def get(name: str) -> ModuleType:
    if name not in names():
        raise ConfigError(f"unknown scenario {name!r}; available: {', '.join(names())}")
    return importlib.import_module(_MODULES[name])


def check(name: str, cfg: RunConfig) -> ModuleType:
    """The module of scenario ``name`` once ``cfg.options`` passed its ``OPTIONS`` schema
    (unknown keys, bad values: ConfigError naming the option and its valid range)."""
    mod = get(name)
    options(cfg.options, mod.OPTIONS, name)
    return mod


def run(name: str, cfg: RunConfig) -> dict:
    """Run scenario ``name`` with ``cfg``; returns its metrics (the run folder is ``cfg.out``).

    The folder first loses a previous run's files (:func:`~opspace.scenarios._run.
    start_run_folder`); Ctrl-C during the run writes what was simulated so far with ``"status":
    "interrupted"`` in ``metrics.json`` (only that status if it came outside the servo loops),
    then raises KeyboardInterrupt; a run that raises leaves ``"status": "failed"``."""
    mod = check(name, cfg)
    start_run_folder(cfg.out, name)
    with interruptible():
        try:
            return mod.run(cfg)
        except KeyboardInterrupt:
            mark_ended(cfg.out, name, "interrupted")
            raise
        except BaseException:
            mark_ended(cfg.out, name, "failed")
            raise


def session(name: str, cfg: RunConfig) -> Session:
    """Scenario ``name`` with ``cfg`` (seed, duration, options; ``cfg.out`` unused) as a
    session, not yet stepped."""
    return check(name, cfg).session(cfg)


__all__ = ["RunConfig", "Session", "names", "get", "check", "run", "session", "start_run_folder",
           "mark_ended"]
