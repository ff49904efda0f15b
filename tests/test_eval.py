"""opspace eval: a trial's result depends only on (scenario, seed, trial), so sequential,
local-parallel and Ray campaigns write the same trials.json; --resume reruns only what is
missing; the success interval is Wilson's."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.stats import binomtest

from opspace.cli import main as cli_main
from opspace.errors import ConfigError
from opspace.strips import evaluation
from opspace.strips.evaluation import wilson_interval

ARGS = ["eval", "avoid", "--trials", "2", "--seed", "3", "--duration", "0.2", "--quiet"]


@pytest.fixture(scope="module")
def sequential(tmp_path_factory):
    out = tmp_path_factory.mktemp("seq")
    assert cli_main([*ARGS, "--out", str(out)]) == 0
    return out


def test_sequential_campaign_files(sequential):
    rows = json.loads((sequential / "trials.json").read_text())
    assert [(r["trial"], r["method"]) for r in rows] == [
        (i, m) for i in range(2) for m in ("strip", "plan", "potential")]
    # each trial's draw is (seed, trial)'s: the same numbers as a fresh generator gives
    for r in rows:
        rng = np.random.default_rng([3, r["trial"]])
        assert r["crossing_x"] == float(rng.uniform(-0.4, 1.2))
    assert not any(k in r for r in rows for k in evaluation.MACHINE_KEYS)
    timings = json.loads((sequential / "timings.json").read_text())
    assert len(timings) == len(rows) and all(t["cpu_s"] > 0 for t in timings)
    summary = json.loads((sequential / "summary.json").read_text())
    for m, s in summary.items():
        k = sum(r["goal_reached"] for r in rows if r["method"] == m)
        assert s["success_ci95"] == pytest.approx(wilson_interval(k, 2))
    md = (sequential / "summary.md").read_text()
    assert "success (95 % CI)" in md and (sequential / "comparison.png").stat().st_size > 0


def test_local_processes_give_identical_trials(sequential, tmp_path):
    assert cli_main([*ARGS, "--out", str(tmp_path), "--workers", "2"]) == 0
    assert (tmp_path / "trials.json").read_bytes() == (sequential / "trials.json").read_bytes()


def test_ray_gives_identical_trials(sequential, tmp_path, monkeypatch):
    import ray  # the opspace[ray] extra, installed by make test
    monkeypatch.setenv("RAY_USAGE_STATS_ENABLED", "0")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        assert cli_main([*ARGS, "--out", str(tmp_path), "--ray", "auto"]) == 0
    finally:
        ray.shutdown()
    assert (tmp_path / "trials.json").read_bytes() == (sequential / "trials.json").read_bytes()


def test_resume_runs_only_missing_trials(sequential, tmp_path, monkeypatch):
    ran = []
    real = evaluation.run_trial

    def counting(*a):
        ran.append(a[2:4])
        return real(*a)

    monkeypatch.setattr(evaluation, "run_trial", counting)
    one = [a if a != "2" else "1" for a in ARGS]  # --trials 1
    assert cli_main([*one, "--out", str(tmp_path)]) == 0
    assert ran == [(0, "strip"), (0, "plan"), (0, "potential")]
    (tmp_path / "trials" / "0000_plan.json").unlink()  # as if interrupted before it finished
    ran.clear()
    assert cli_main([*ARGS, "--out", str(tmp_path), "--resume"]) == 0
    assert ran == [(0, "plan"), (1, "strip"), (1, "plan"), (1, "potential")]
    assert (tmp_path / "trials.json").read_bytes() == (sequential / "trials.json").read_bytes()
    kept = [t.get("resumed", False) for t in json.loads((tmp_path / "timings.json").read_text())]
    assert kept == [True, False, True, False, False, False]
    assert "4 runs (1 worker, 2 kept from before)" in (tmp_path / "summary.md").read_text()
    # another campaign's trials are never mixed in
    with pytest.raises(ConfigError, match="another campaign"):
        evaluation.evaluate("avoid", 2, 4, tmp_path, 0.2, resume=True)


@pytest.mark.parametrize("k,n", [(0, 5), (3, 10), (12, 12), (37, 100)])
def test_wilson_interval_matches_scipy(k, n):
    ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method="wilson")
    assert wilson_interval(k, n) == pytest.approx((ci.low, ci.high), abs=1e-12)


def test_wilson_interval_holds_the_observed_rate():
    """lo ≤ k/n ≤ hi for every k of n up to 60, and the interval of 0 (or n) successes starts (or
    ends) exactly at 0 (or 1): the rounding of the formula put the lower end of 0/12 at 2.8e-17
    and made the comparison plot's error bar negative (matplotlib refuses it)."""
    for n in range(1, 61):
        for k in range(n + 1):
            lo, hi = wilson_interval(k, n)
            assert 0.0 <= lo <= k / n <= hi <= 1.0, (k, n)
        assert wilson_interval(0, n)[0] == 0.0 and wilson_interval(n, n)[1] == 1.0


def test_bad_arguments(tmp_path, capsys):
    with pytest.raises(ConfigError, match="successes"):
        wilson_interval(3, 2)
    assert cli_main(["eval", "avoid", "--trials", "0", "--out", str(tmp_path)]) == 2
    assert cli_main(["eval", "avoid", "--trials", "1", "--workers", "0", "--duration", "0.01",
                     "--out", str(tmp_path)]) == 2
    assert "--workers must be an integer with 1 ≤ x" in capsys.readouterr().err
