"""``opspace soak``: long runs that look for drift — a scenario kept busy for many simulated
minutes, its figures per window (one simulated minute by default), the process's memory at the
end of each window, and a hash of its log.

- **avoid-many**: the platform drives the 5.4 m line among the 12 obstacles and, each time it
  arrives, is sent back to the other end (a new straight plan from where it stands): the
  obstacles keep crossing its path for the whole soak. Per window: the least clearance (m,
  MuJoCo geometry), contact steps, laps completed, protective stops, the largest base tracking
  error (m) and the strip update's CPU time (p99, ms).
- **carry**: the two platforms carry the 8 kg load, decentralized over the in-process bus at
  ``rate_hz`` (default 20 Hz, 10 ms latency): lifted 10 cm, then back and forth along the carry
  scenario's path (0.6 m sideways, 0.4 m on turning 0.3 rad, and back: 10 s a cycle) to the end.
  Per window: the load's position error (rms and max, m) and the internal force error (rms, N),
  both while carried (after the ramp), the grasp force peak (N) and whether the team stopped.

The log is not kept (10 minutes at 1 kHz would be gigabytes — and memory growth is what is
measured): its hash is: ``log_sha256`` is the SHA-256 of every step's MuJoCo ``time``, ``qpos``,
``qvel``, ``ctrl``, mocap positions and the session's logged sample (its channels in name order,
as float64) — the bytes ``log.npz`` would hold, in step order. The same seed gives the same hash.

Each window also holds ``log_sha256`` of the log up to its end: two runs agree up to the last
window whose hashes are equal.

Memory: ``rss_mb`` is the process's resident set (``VmRSS``) at the end of each window; drift is
the last window's minus the first's.
"""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path

import numpy as np

from opspace._validate import number
from opspace.errors import ConfigError

__all__ = ["SOAKS", "soak", "carry_soak_path", "rss_mb", "main"]

SOAKS = ("avoid-many", "carry")
CYCLE_S = 10.0  # s: one back-and-forth of the carry soak's path


def rss_mb() -> float:
    """The process's resident set size (MB, ``VmRSS`` of ``/proc/self/status``); NaN where
    there is no /proc."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


class _LogHash:
    """SHA-256 of a run's log, step by step (see the module docstring)."""

    def __init__(self):
        self.h = hashlib.sha256()

    @staticmethod
    def state(data) -> bytes:
        """The plant's time, qpos and qvel as a step logs them (taken before it steps)."""
        return b"".join((np.float64(data.time).tobytes(), data.qpos.tobytes(),
                         data.qvel.tobytes()))

    def add(self, state: bytes, data, sample: dict) -> None:
        """One step: its :meth:`state`, then (after it: the plant's step does not change them)
        the torques it commanded (``ctrl``) and the mocap bodies where it put them, then the
        sample the session logged."""
        u = self.h.update
        u(state)
        u(data.ctrl.tobytes())
        u(data.mocap_pos.tobytes())
        for k in sorted(sample):
            u(np.asarray(sample[k], dtype=np.float64).tobytes())

    def hexdigest(self) -> str:
        """The hash of the log so far (the hash goes on)."""
        return self.h.copy().hexdigest()


def carry_soak_path(duration: float, lift: float = 0.10) -> list:
    """Waypoints (times from the end of the ramp, s; displacement, m; yaw, rad) of the carry
    soak: lifted ``lift`` in 1 s, then cycles of :data:`CYCLE_S` s — 0.6 m sideways (2 s), 0.4 m
    on turning 0.3 rad (2 s), 1 s still, back the same way (2 s + 2 s), 1 s still — until
    ``duration`` (s) is covered."""
    home, side, far = (0.0, 0.0, lift), (0.0, 0.6, lift), (0.4, 0.6, lift)
    path = [(0.0, (0.0, 0.0, 0.0), 0.0), (1.0, home, 0.0)]
    t = 1.0
    while t < duration:
        path += [(t + 2.0, side, 0.0), (t + 4.0, far, 0.3), (t + 5.0, far, 0.3),
                 (t + 7.0, side, 0.0), (t + 9.0, home, 0.0), (t + CYCLE_S, home, 0.0)]
        t += CYCLE_S
    return path


# ---------------------------------------------------------------------------- avoid-many
class _AvoidManySoak:
    """avoid-many sent back and forth: each arrival a new straight plan to the other end."""

    def __init__(self, seed: int, duration: float):
        from opspace.scenarios import avoid_many
        from opspace.strips.scenario import AvoidanceSession

        self.spec = spec = avoid_many.spec(seed, duration=duration)  # obstacles move to the end
        self.s = AvoidanceSession(spec, "strip", seed=seed, duration=duration, record=False)
        self.ends = (np.asarray(spec.goal, float), np.asarray(spec.start, float))
        self.laps = 0
        self.plant = self.s.plant
        self._reset()

    def _reset(self) -> None:
        self.w = {"clearance_min_m": np.inf, "contact_steps": 0, "laps": 0,
                  "base_tracking_err_max_m": 0.0}
        self._stops0 = len(self.s.reflexes.events)

    def step(self) -> dict:
        s = self.s
        s.step()
        ex = s.executor
        if ex.state == "done":  # arrived (the executor's arrival): back to the other end
            self.laps += 1
            self.w["laps"] += 1
            self._turn()
        last = s.last
        w = self.w
        w["clearance_min_m"] = min(w["clearance_min_m"], float(last["clearance"]))
        w["contact_steps"] += int(last["contact"] > 0)
        w["base_tracking_err_max_m"] = max(w["base_tracking_err_max_m"], last["base_err"])
        return last

    def _turn(self) -> None:
        from opspace.recipes import Q_ARM
        from opspace.strips.planner import straight_line

        s, ex = self.s, self.s.executor
        goal = self.ends[self.laps % 2]
        q0 = ex.strip.Q[-1].copy()  # where it arrived
        ex.restart(straight_line(q0, np.r_[goal, Q_ARM]))
        s.plan_xy = np.array([q0[:2], goal[:2]])

    def window(self) -> dict:
        s, w = self.s, dict(self.w)
        cpu = np.asarray(s.executor.log.update_cpu_s, float) * 1e3
        w["strip_update_cpu_ms_p99"] = float(np.percentile(cpu, 99)) if cpu.size else None
        stops = [e for e in s.reflexes.events[self._stops0:] if e.kind != "torque_rate_limited"]
        w["protective_stops"] = len(stops)
        # the per-update lists are the soak's to consume: emptied each window (bounded memory)
        s.executor.log.update_s.clear()
        s.executor.log.update_cpu_s.clear()
        s.update_ms.clear()
        self._reset()
        return w

    def summary(self) -> dict:
        ex = self.s.executor
        return {"laps": self.laps, "tunnel_broken_events": int(ex.failures),
                "replans": int(ex.replans), "protective_stop": bool(self.s.reflexes.stopped)}

    def close(self) -> None:
        pass


# ---------------------------------------------------------------------------- carry
class _CarrySoak:
    """The two-platform carry, decentralized at ``rate_hz``, back and forth (module doc)."""

    def __init__(self, seed: int, duration: float, rate_hz: float, latency: float):
        from opspace.cooperation import ChannelModel, carry_scene
        from opspace.cooperation.bus import MODE_STOPPING
        from opspace.cooperation.runner import T_GRASP, TeamSession, Variant
        from opspace.cooperation.scenario import variant_name
        from opspace.scenarios.carry import make_mission

        scene = carry_scene(2)
        self.mission = mission = make_mission(scene, path=carry_soak_path(duration))
        variant = Variant(variant_name(rate_hz, latency),
                          channel=ChannelModel(rate_hz, latency, seed=seed))
        # a one-sample recorder: the soak reads each step's sample (TeamSession.last), no log
        self.s = TeamSession(scene, mission, variant, duration=0.001)
        self.plant = self.s.plant
        self.t_carry = T_GRASP + mission.ramp_time
        self.scene = scene
        self.mode_stopping = MODE_STOPPING
        self._reset()

    def _reset(self) -> None:
        self.n = 0
        self.w = {"e2": 0.0, "f2": 0.0, "e_max": 0.0, "grasp_force_peak_n": 0.0,
                  "stopped": False}

    def step(self) -> dict:
        s = self.s
        s.step()
        last, w = s.last, self.w
        if self.plant.time - self.plant.dt >= self.t_carry:  # the step's time (before stepping)
            e = float(last["obj_err"])
            df = np.asarray(last["tension"]) - np.asarray(last["tension_d"])
            w["e2"] += e * e
            w["f2"] += float(df @ df) / df.size
            w["e_max"] = max(w["e_max"], e)
            self.n += 1
        w["grasp_force_peak_n"] = max(w["grasp_force_peak_n"], float(np.max(last["grasp_force"])))
        w["stopped"] = w["stopped"] or bool(np.any(last["mode"] >= self.mode_stopping))
        return last

    def window(self) -> dict:
        w, n = self.w, max(self.n, 1)
        out = {"object_pos_rms_m": float(np.sqrt(w["e2"] / n)) if self.n else None,
               "object_pos_max_m": w["e_max"] if self.n else None,
               "internal_force_rms_err_n": float(np.sqrt(w["f2"] / n)) if self.n else None,
               "grasp_force_peak_n": w["grasp_force_peak_n"], "stopped": w["stopped"]}
        self._reset()
        return out

    def summary(self) -> dict:
        s = self.s
        dropped = bool(s.released_at is not None or s.grip.released.any()
                       or s.last["obj_pos"][2] < self.scene.stand_top - 0.05)
        stats = s.team.stats()
        return {"load_dropped": dropped, "messages_sent": int(stats.sent),
                "messages_lost": int(stats.dropped),
                "messages_rejected": int(stats.malformed + stats.out_of_order)}

    def close(self) -> None:
        self.s.close()


def soak(name: str, minutes: float, *, seed: int = 0, window_s: float = 60.0,
         rate_hz: float = 20.0, latency: float = 0.010, progress: bool = False) -> dict:
    """Run soak ``name`` (:data:`SOAKS`) for ``minutes`` simulated minutes; returns
    ``{"windows": [...], "log_sha256": ..., "drift": {...}, ...}`` (module docstring).
    ``rate_hz``, ``latency`` (s): the carry's bus."""
    if name not in SOAKS:
        raise ConfigError(f"unknown soak {name!r}; available: {', '.join(SOAKS)}")
    minutes = number(minutes, "soak minutes", 0.0, 1e4, lo_open=True)
    window_s = number(window_s, "soak window (s)", 0.0, 1e6, lo_open=True)
    duration = 60.0 * minutes
    if name == "carry":
        run = _CarrySoak(seed, duration, rate_hz, latency)
    else:
        run = _AvoidManySoak(seed, duration)
    steps = int(round(duration / run.plant.dt))
    per_window = max(1, int(round(window_s / run.plant.dt)))
    log = _LogHash()
    windows = []
    c0, t0 = time.thread_time(), time.perf_counter()
    try:
        data = run.plant.data
        for i in range(steps):
            state = log.state(data)  # the plant's state as the step logs it (before stepping)
            sample = run.step()
            log.add(state, data, sample)
            if (i + 1) % per_window == 0 or i + 1 == steps:
                w = {"t_end_s": round((i + 1) * run.plant.dt, 6), **run.window(),
                     "rss_mb": rss_mb(), "log_sha256": log.hexdigest()}  # (the log so far)
                windows.append(w)
                if progress:
                    print(f"  {name} {w['t_end_s']:7.1f} s: "
                          + ", ".join(f"{k} {_fmt(v)}" for k, v in w.items()
                                      if k not in ("t_end_s", "log_sha256")),
                          flush=True)
    finally:
        run.close()
    cpu, wall = time.thread_time() - c0, time.perf_counter() - t0
    out = {"soak": name, "seed": seed, "minutes": minutes, "window_s": window_s,
           "log_sha256": log.hexdigest(), "windows": windows, **run.summary(),
           "drift": _drift(windows), "cpu_s": cpu, "wall_s": wall,
           "realtime_factor_cpu": duration / cpu if cpu > 0 else None}
    if name == "carry":
        out.update(bus_rate_hz=rate_hz, bus_latency_s=latency)
    return out


def _drift(windows: list[dict]) -> dict:
    """Last window's figures minus the first's (numbers only)."""
    if not windows:
        return {}
    a, b = windows[0], windows[-1]
    return {k: b[k] - a[k] for k in a if k != "t_end_s" and isinstance(a[k], float)
            and isinstance(b.get(k), float) and np.isfinite(a[k]) and np.isfinite(b[k])}


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def table(result: dict) -> str:
    """The windows of one soak as a Markdown table."""
    ws = result["windows"]
    keys = [k for k in ws[0] if k not in ("t_end_s", "log_sha256")] if ws else []
    lines = ["| window end (s) | " + " | ".join(keys) + " |", "|---" * (len(keys) + 1) + "|"]
    lines += ["| " + " | ".join([_fmt(w["t_end_s"])] + [_fmt(w[k]) for k in keys]) + " |"
              for w in ws]
    return "\n".join(lines)


def main(args) -> int:
    """``opspace soak NAME… --minutes M --repeat R``: each soak R times (same seed), its table
    and whether the log hashes agree; writes ``soak-NAME.json`` and ``soak-NAME.md`` in
    ``--out``. Exit 1 when the hashes of the repetitions differ."""
    from opspace.scenarios._run import plain

    names = args.names or SOAKS
    bad = [n for n in names if n not in SOAKS]
    if bad:  # before anything runs
        raise ConfigError(f"unknown soak(s) {', '.join(bad)}; available: {', '.join(SOAKS)}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ok = True
    for name in names:
        runs = [soak(name, args.minutes, seed=args.seed, window_s=args.window,
                     rate_hz=args.rate_hz, latency=args.latency, progress=not args.quiet)
                for _ in range(args.repeat)]
        hashes = [r["log_sha256"] for r in runs]
        same = len(set(hashes)) == 1
        ok &= same
        res = {**runs[0], "repeats": len(runs), "log_sha256_runs": hashes,
               "same_log_hash": same, "rss_mb_runs": [[w["rss_mb"] for w in r["windows"]]
                                                      for r in runs]}
        (out / f"soak-{name}.json").write_text(json.dumps(plain(res), indent=1) + "\n")
        md = (f"{name}: {args.minutes:g} simulated min, seed {args.seed}, log sha256 "
              f"{hashes[0][:16]}… ({len(runs)} run(s): {'same' if same else 'DIFFERENT'})\n\n"
              + table(runs[0]))
        (out / f"soak-{name}.md").write_text(md + "\n")
        print(md)
    print(f"written: {out.resolve()}")
    return 0 if ok else 1
