"""``opspace soak`` (a few simulated seconds, not the 10 minutes): the log hash is the hash of
the log a recorded run holds, the same seed gives it again, and the carry soak's window figures
are the run's metrics computed from its full log (compute_metrics)."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from opspace import cli
from opspace.soak import carry_soak_path, soak


def _recorded_carry(duration: float, rate_hz: float, latency: float):
    """The carry soak's run, recorded in full (TeamSession with its Recorder)."""
    from opspace.cooperation import ChannelModel, carry_scene
    from opspace.cooperation.runner import TeamSession, Variant
    from opspace.scenarios.carry import make_mission

    scene = carry_scene(2)
    mission = make_mission(scene, path=carry_soak_path(duration))
    s = TeamSession(scene, mission, Variant("v", channel=ChannelModel(rate_hz, latency)),
                    duration=duration)
    for _ in range(s.steps):
        s.step()
    s.close()
    return s


def test_carry_soak_hash_is_the_logs_and_windows_are_the_metrics():
    r = soak("carry", 1.2 / 60.0, window_s=1.2, rate_hz=20.0, latency=0.010)
    s = _recorded_carry(1.2, 20.0, 0.010)
    log = s.rec.log()
    h = hashlib.sha256()  # the log's bytes, step by step, channels in name order
    chans = sorted(s.last)
    for i in range(log["time"].size):
        for k in ("time", "qpos", "qvel", "ctrl", "mocap_pos"):
            if k in log:  # (a scene without mocap bodies has no mocap_pos)
                h.update(np.asarray(log[k][i], np.float64).tobytes())
        for k in chans:
            h.update(np.asarray(log[k][i], np.float64).tobytes())
    assert r["log_sha256"] == h.hexdigest() == r["windows"][-1]["log_sha256"]
    m = s.metrics()
    (w,) = r["windows"]
    assert w["object_pos_rms_m"] == pytest.approx(m["object_pos_rms_m"], rel=1e-9)
    assert w["internal_force_rms_err_n"] == pytest.approx(m["internal_force_rms_err_n"], rel=1e-9)
    assert w["object_pos_max_m"] == pytest.approx(m["object_pos_max_m"], rel=1e-12)
    assert not r["load_dropped"] and w["rss_mb"] > 0


def test_avoid_many_soak_same_seed_same_hash_cli(tmp_path, capsys):
    import json

    args = ["soak", "avoid-many", "--minutes", str(2.0 / 60.0), "--window", "1.0",
            "--repeat", "2", "--quiet", "--out", str(tmp_path)]
    assert cli.main(args) == 0
    res = json.loads((tmp_path / "soak-avoid-many.json").read_text())
    a, b = res["log_sha256_runs"]
    assert a == b and res["same_log_hash"] and len(res["windows"]) == 2
    other = soak("avoid-many", 0.5 / 60.0, seed=1)  # another obstacle layout: another log
    assert other["log_sha256"] != a
    assert "| window end (s) |" in capsys.readouterr().out


def test_soak_bad_input():
    from opspace.errors import ConfigError

    with pytest.raises(ConfigError, match="unknown soak"):
        soak("reach", 1.0)
    with pytest.raises(ConfigError, match="soak minutes"):
        soak("carry", float("nan"))
    assert cli.main(["soak", "carry", "--minutes", "-1"]) == 2
    assert cli.main(["soak", "carry", "nope"]) == 2  # before the carry runs
