"""Every scenario is a :class:`~opspace.session.Session`: it steps one servo period of its own
``dt``, logs finite samples, and the same seed gives the same samples; ``servo_loop`` and
``finish_run`` time and report it; ``opspace eval``'s trial is a pure function."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from opspace import scenarios
from opspace.session import LoopTime, Session, servo_loop

STEPS = 25


def _cfg(tmp_path, **kw):
    return scenarios.RunConfig(out=tmp_path, duration=1.0, progress=False, report=False, **kw)


def _close(s):
    if hasattr(s, "close"):
        s.close()


@pytest.mark.parametrize("name", scenarios.names())
def test_every_scenario_is_a_session_that_steps_its_dt(name, tmp_path):
    s = scenarios.session(name, _cfg(tmp_path))
    try:
        assert isinstance(s, Session)
        assert s.record() == {}  # nothing logged before the first step
        t0 = float(s.plant.data.time)
        for _ in range(STEPS):
            s.step()
        # one step is one plant step of the session's own dt (MuJoCo's clock, not the session's)
        assert s.dt == s.plant.model.opt.timestep
        assert math.isclose(float(s.plant.data.time) - t0, STEPS * s.dt, rel_tol=1e-12)
        sample = s.record()
        assert sample
        for k, v in sample.items():
            assert np.all(np.isfinite(np.asarray(v, float))), (name, k)
        rec = getattr(s, "rec", None)
        if rec is not None:  # what record() returns is what the log holds for the last step
            assert rec.n == STEPS
            for k, v in sample.items():
                if k in rec.arrays:
                    np.testing.assert_array_equal(rec.arrays[k][rec.n - 1], v, err_msg=k)
    finally:
        _close(s)


@pytest.mark.parametrize("name", ["reach", "door", "carry"])
def test_same_seed_same_samples(name, tmp_path):
    runs = []
    for _ in range(2):
        s = scenarios.session(name, _cfg(tmp_path, seed=3))
        try:
            out = []
            for _ in range(STEPS):
                s.step()
                out.append({k: np.array(v, float) for k, v in s.record().items()})
            runs.append(out)
        finally:
            _close(s)
    for a, b in zip(*runs, strict=True):
        assert a.keys() == b.keys()
        for k in a:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_servo_loop_times_and_finish_run_reports_realtime_factors(tmp_path):
    s = scenarios.session("reach", _cfg(tmp_path, seed=0))
    loop = servo_loop(s, 200, progress=False)
    assert isinstance(loop, LoopTime) and loop > 0 and loop.cpu_s > 0
    assert loop.sim_s == pytest.approx(200 * s.dt)
    assert float(s.plant.data.time) == pytest.approx(loop.sim_s)
    import pickle  # worker processes send their loop times back

    back = pickle.loads(pickle.dumps(loop))
    assert (float(back), back.cpu_s, back.sim_s) == (float(loop), loop.cpu_s, loop.sim_s)

    from opspace.scenarios._run import finish_run

    metrics = s.metrics()
    finish_run(_cfg(tmp_path), plant=s.plant, recorder=s.rec, metrics=metrics, name="reach",
               description="", params={}, plots=[], loops={"": loop, "again": loop})
    written = json.loads((tmp_path / "metrics.json").read_text())
    for suffix in ("", "_again"):
        assert written[f"realtime_factor{suffix}"] == pytest.approx(loop.sim_s / float(loop))
        assert written[f"realtime_factor_cpu{suffix}"] == pytest.approx(loop.sim_s / loop.cpu_s)
    assert written["duration_s"] == pytest.approx(200 * s.dt)
    assert metrics["realtime_factor"] == written["realtime_factor"]  # the caller's dict too
    # report=False: the data files only (no plots, thumbnail or report page)
    assert sorted(p.name for p in tmp_path.iterdir()) == \
        ["log.mcap", "log.npz", "meta.json", "metrics.json", "scene.xml"]


@pytest.mark.once
def test_an_eval_trial_is_a_pure_function_of_scenario_seed_and_trial(tmp_path):
    """``opspace eval``'s unit: the trial's spec from (scenario, seed, trial), its session driven
    to the end (``run_avoidance``); twice the same metrics, another trial another crossing."""
    from opspace.strips.evaluation import trial_spec
    from opspace.strips.scenario import run_avoidance

    def unit(trial):
        spec, drawn = trial_spec("avoid", 5, trial, duration=0.6)
        cfg = _cfg(tmp_path, seed=5 + trial)
        return drawn, run_avoidance(cfg, spec, "plan", report=False)

    timing = ("strip_update_ms", "strip_update_cpu_ms")
    (da, a), (db, b) = unit(2), unit(2)
    assert da == db
    keys = [k for k in a if not k.startswith(timing)]
    assert keys == [k for k in b if not k.startswith(timing)]
    for k in keys:
        assert a[k] == b[k] or (isinstance(a[k], float) and math.isnan(a[k]) and math.isnan(b[k]))
    dc, _ = unit(3)
    assert (dc["crossing_x"], dc["speed2"]) != (da["crossing_x"], da["speed2"])
