"""Benchmark metrics from the recorded time series of one episode (definitions: ``docs/metrics.md``).

Everything is computed from the true state (``SwarmSim.formation_errors``, the fault ground truth) sampled at
the control rate, ``t_k = k dt`` after step ``k = 1..T``, for the followers while they fly. The inputs are
plain arrays so every function can be checked against a hand-computed case (``tests/test_metrics.py``):

* :func:`recovery_time`, :func:`window_rms`, :func:`first_time`, :func:`alarm_onsets`: the building blocks;
* :func:`onset_windows`: each faulty follower's onsets and the window from each to its next onset or the end;
* :func:`episode_metrics`: one episode's swarm-level values and per-onset records (the benchmark's rows);
* :data:`METRICS` / :data:`GROUPS`: the registry of the benchmark's columns (key, label, unit scale, which way is
  better) and :func:`episode_value`, a metric's one value per episode (the mean over the onsets for the
  per-onset ones), the sample its interval is taken over (``baselines.stats``).

Recovery: after an onset at ``t0`` the error is back within its band ``max(floor, 2 x its RMS over the
``PRE_S`` s before t0)`` (floors ``BAND_FLOOR_M``) and stays there for ``HOLD_S`` s, before the window ends.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarm_env.dynamics import STATUS_NAMES
from swarm_env.faults import INCIPIENT, INTERMITTENT, KIND_CODE, LOE, OVER, PROPELLER

HOLD_S = 2.0
"""Recovery: the error stays within its band this long [s]."""
PRE_S = 5.0
"""The pre-fault reference window [s] of the recovery band."""
BAND_FLOOR_M = {"formation": 0.02, "height": 0.003}
"""Floors of the recovery bands [m] (a noise-free pre-fault flight has a zero RMS)."""
ISOLATION_AFTER_S = 3.0
"""Isolation is judged this long after the onset [s] (or at the window's last flown sample if earlier)."""
ESTIMATION_AFTER_S = 2.0
"""The effectiveness estimation error is taken from this long after the onset [s] to the window's end."""
EFFECTIVENESS_KINDS = frozenset({LOE, OVER, INTERMITTENT, INCIPIENT, PROPELLER})
"""Fault kinds whose ground truth is a multiplicative effectiveness (the estimate's meaning); the estimation
error of bias, stuck, float and hard-over faults is not an effectiveness error and is left out."""
TRACE_BEFORE_S, TRACE_AFTER_S = 2.0, 10.0
"""The window of the error-vs-time traces around each onset [s] (the onset figure)."""


def recovery_time(t, err, t0: float, band: float, hold_s: float, t_end: float) -> float:
    """Seconds from ``t0`` until ``err`` is within ``band`` and stays there for ``hold_s`` (inf if that does not
    happen with samples ``t0 <= t < t_end``; 0 if it never left the band). NaN samples (not flying) break a run."""
    t, err = np.asarray(t, dtype=float), np.asarray(err, dtype=float)
    sel = (t >= t0) & (t < t_end)
    ts, below = t[sel], (err[sel] <= band)  # NaN compares False
    if ts.size == 0:
        return math.inf
    # start index of the run of `below` each sample belongs to
    idx = np.arange(ts.size)
    starts = np.where(below & ~np.concatenate(([False], below[:-1])), idx, -1)
    run_start = np.maximum.accumulate(starts)
    ok = below & (run_start >= 0)
    held = np.flatnonzero(ok & (ts - ts[np.maximum(run_start, 0)] >= hold_s - 1e-9))
    return float(ts[run_start[held[0]]] - t0) if held.size else math.inf


def window_rms(x, mask) -> float:
    """RMS of ``x`` over the samples in ``mask`` (NaN if none)."""
    x = np.asarray(x, dtype=float)[np.asarray(mask, dtype=bool)]
    return float(np.sqrt(np.mean(x * x))) if x.size else math.nan


def window_max(x, mask) -> float:
    """Largest ``x`` over the samples in ``mask`` (NaN if none)."""
    x = np.asarray(x, dtype=float)[np.asarray(mask, dtype=bool)]
    return float(x.max()) if x.size else math.nan


def first_time(t, flag, t0: float, t_end: float) -> float:
    """Seconds from ``t0`` to the first sample ``t0 <= t < t_end`` where ``flag`` holds (inf if none)."""
    t = np.asarray(t, dtype=float)
    hit = np.flatnonzero(np.asarray(flag, dtype=bool) & (t >= t0) & (t < t_end))
    return float(t[hit[0]] - t0) if hit.size else math.inf


def alarm_onsets(flag, healthy) -> int:
    """Number of alarms raised on healthy time: samples where ``flag`` turns on (off at the previous sample, or
    the first sample) while ``healthy``. Arrays (T, ...) over time, counted over every other axis."""
    flag, healthy = np.asarray(flag, dtype=bool), np.asarray(healthy, dtype=bool)
    prev = np.concatenate([np.zeros_like(flag[:1]), flag[:-1]])
    return int((flag & ~prev & healthy).sum())


@dataclass(frozen=True)
class Onset:
    """One onset of a faulty follower: the motors, kinds and magnitudes of the faults that start at ``t0``,
    and the window ``[t0, t_end)`` to the follower's next onset or the episode's end."""

    follower: int
    t0: float
    t_end: float
    motors: tuple[int, ...]
    kinds: tuple[str, ...]
    magnitudes: tuple


def onset_windows(specs, episode_s: float) -> list[Onset]:
    """The onsets of ``specs`` (FaultSpec) that fall within the episode, per follower in time order."""
    by_follower: dict[int, dict[float, list]] = {}
    for s in specs:
        if s.onset_s < episode_s:
            by_follower.setdefault(int(s.vehicle), {}).setdefault(float(s.onset_s), []).append(s)
    out = []
    for v in sorted(by_follower):
        times = sorted(by_follower[v])
        for j, t0 in enumerate(times):
            group = by_follower[v][t0]
            t_end = times[j + 1] if j + 1 < len(times) else episode_s + 1e-9
            out.append(
                Onset(
                    v,
                    t0,
                    t_end,
                    tuple(int(s.motor) for s in group),
                    tuple(s.kind for s in group),
                    tuple(s.magnitude for s in group),
                )
            )
    return out


def _nanmean(x) -> float:
    """Mean over the finite entries (NaN where there is none: e.g. the motor metrics of ground robots)."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    return float(x.mean()) if x.size else math.nan


def episode_metrics(series: dict, specs, dt: float, settle_s: float) -> tuple[dict, list[dict]]:
    """Swarm-level values and per-onset records of one episode.

    ``series`` holds arrays over the T recorded steps (``t = (1..T) dt``) for N followers: ``flying`` (T, N)
    bool (alive after the step), ``formation`` / ``height`` (T, N) the true ``||(e_f, e_l)||`` and ``|e_h|``
    [m]; ``status`` (N,) final status codes, ``crash_s`` (N,) crash times (inf: flew to the end), ``return``
    (N,), ``effort`` / ``saturation`` (N,) the follower's mean ``((F_c - F_hover) / F_max)^2`` over its motors and
    the fraction of its motor-samples at 0 or F_max; for policies with an observer also ``detected`` (T, N, 4)
    bool, ``effectiveness_hat`` and ``effectiveness`` (T, N, 4) (estimate and truth) and ``active`` (T, N, 4)
    bool (the fault has started); for a mixed formation ``ground`` (N,) bool, the ground robots (their height and
    motor entries NaN), which adds each type's formation RMSE and crash rate. ``specs``: the episode's FaultSpec."""
    flying, form, height = series["flying"], series["formation"], series["height"]
    T, N = flying.shape
    t = dt * np.arange(1, T + 1)
    episode_s = T * dt
    status, crash_s = series["status"], series["crash_s"]
    settled = flying & (t[:, None] >= settle_s)
    per_follower = np.array([window_rms(form[:, v], settled[:, v]) for v in range(N)])
    per_follower_h = np.array([window_rms(height[:, v], settled[:, v]) for v in range(N)])
    finite = per_follower[np.isfinite(per_follower)]
    crashed = status > 0
    swarm: dict = {
        "crash_rate": float(crashed.mean()),
        **{f"crash_rate_{name}": float((status == code).mean()) for code, name in enumerate(STATUS_NAMES) if code},
        "formation_rmse_m": float(finite.mean()) if finite.size else math.nan,
        "worst_formation_rmse_m": float(finite.max()) if finite.size else math.nan,
        "height_rmse_m": float(np.nanmean(per_follower_h)) if np.isfinite(per_follower_h).any() else math.nan,
        "control_effort": _nanmean(series["effort"]),
        "saturation_fraction": _nanmean(series["saturation"]),
        "return": float(np.mean(series["return"])),
    }
    ground = series.get("ground")
    if ground is not None and ground.any():  # a mixed formation: each follower type on its own
        for name, rows in (("qball", ~ground), ("qbot", ground)):
            vals = per_follower[rows]
            vals = vals[np.isfinite(vals)]
            swarm[f"formation_rmse_{name}_m"] = float(vals.mean()) if vals.size else math.nan
            swarm[f"crash_rate_{name}"] = float(crashed[rows].mean()) if rows.any() else math.nan
    observer = "detected" in series
    if observer:
        det = series["detected"]
        healthy = flying[:, :, None] & ~series["active"]
        minutes = healthy.sum() * dt / 60.0
        swarm["false_alarms_per_motor_min"] = float(alarm_onsets(det, healthy) / minutes) if minutes > 0 else math.nan
        swarm["false_alarm_time_fraction"] = float((det & healthy).sum() / healthy.sum()) if healthy.any() else math.nan
    records = []
    for o in onset_windows(specs, episode_s):
        v = o.follower
        win = (t >= o.t0) & (t < o.t_end)
        post = win & flying[:, v]
        pre = (t >= o.t0 - PRE_S) & (t < o.t0) & flying[:, v]
        crashed_in = bool(o.t0 <= crash_s[v] < o.t_end)
        rec = {
            "follower": v,
            "onset_s": o.t0,
            "window_end_s": min(o.t_end, episode_s),
            "motors": list(o.motors),
            "kinds": list(o.kinds),
            "magnitudes": list(o.magnitudes),
            "lost_before": bool(crash_s[v] < o.t0),
            "crashed": crashed_in,
            "crash_kind": STATUS_NAMES[int(status[v])] if crashed_in else None,
        }
        if rec["lost_before"]:  # the follower crashed before this onset: nothing to measure (the crash is counted)
            rec["crashed"] = None
            records.append(rec)
            continue
        for name, err in (("formation", form[:, v]), ("height", height[:, v])):
            band = max(BAND_FLOOR_M[name], 2.0 * window_rms(err, pre)) if pre.any() else BAND_FLOOR_M[name]
            rec[f"peak_{name}_m"] = window_max(err, post)
            rec[f"{name}_rmse_m"] = window_rms(err, post)
            rec_s = recovery_time(t, np.where(flying[:, v], err, np.nan), o.t0, band, HOLD_S, o.t_end)
            recovered = math.isfinite(rec_s) and not crashed_in  # lost later in the window: not recovered
            rec[f"{name}_recovered"] = recovered
            rec[f"{name}_recovery_s"] = rec_s if recovered else math.nan
            rec[f"{name}_band_m"] = band
        if observer:
            motors = list(o.motors)
            flag = series["detected"][:, v, motors].any(axis=1)
            delay = first_time(t, flag & flying[:, v], o.t0, o.t_end)
            rec["detected"] = math.isfinite(delay)
            rec["detection_delay_s"] = delay if math.isfinite(delay) else math.nan
            flown = np.flatnonzero(post & (t <= o.t0 + ISOLATION_AFTER_S + 1e-9))
            if flown.size:
                k = flown[-1]
                flagged = set(np.flatnonzero(series["detected"][k, v]).tolist())
                faulty = set(np.flatnonzero(series["active"][k, v]).tolist())
                rec["isolated"] = flagged == faulty
            else:
                rec["isolated"] = None
            eff = [m for m, kind in zip(motors, o.kinds, strict=True) if KIND_CODE[kind] in EFFECTIVENESS_KINDS]
            est = post & (t >= o.t0 + ESTIMATION_AFTER_S)
            if eff and est.any():
                e = series["effectiveness_hat"][est][:, v, eff] - series["effectiveness"][est][:, v, eff]
                rec["estimation_rmse"] = float(np.sqrt(np.mean(e * e)))
            else:
                rec["estimation_rmse"] = math.nan
        records.append(rec)
    return swarm, records


# ----------------------------------------------------------------------------------------------- the registry
@dataclass(frozen=True)
class Metric:
    """One column of the benchmark's tables: ``key`` in the episode (or onset) records, its ``label``, the
    ``group`` (table) it belongs to, the ``scale`` to its printed unit and format, and which way is better."""

    key: str
    label: str
    group: str  # "fault" (faulty followers after each onset), "swarm", "observer"
    scale: float = 1.0
    fmt: str = "{:.2f}"
    better: str = "low"  # "low" or "high"
    per_onset: bool = False
    conditional: bool = False  # defined only where an event happened (recovery, detection): never in bold


METRICS = (
    Metric("crashed", "crash after onset", "fault", 1.0, "{:.2f}", per_onset=True),
    Metric("peak_formation_m", "peak formation dev. [cm]", "fault", 100.0, "{:.1f}", per_onset=True),
    Metric("formation_rmse_m", "formation RMSE [cm]", "fault", 100.0, "{:.1f}", per_onset=True),
    Metric("formation_recovered", "formation recovered", "fault", 1.0, "{:.2f}", "high", per_onset=True),
    Metric("formation_recovery_s", "formation recovery [s]", "fault", 1.0, "{:.2f}", per_onset=True, conditional=True),
    Metric("peak_height_m", "peak height dev. [cm]", "fault", 100.0, "{:.2f}", per_onset=True),
    Metric("height_rmse_m", "height RMSE [cm]", "fault", 100.0, "{:.2f}", per_onset=True),
    Metric("height_recovered", "height recovered", "fault", 1.0, "{:.2f}", "high", per_onset=True),
    Metric("height_recovery_s", "height recovery [s]", "fault", 1.0, "{:.2f}", per_onset=True, conditional=True),
    Metric("crash_rate", "crash rate", "swarm", 1.0, "{:.3f}"),
    Metric("crash_rate_collision", "collision rate", "swarm", 1.0, "{:.3f}"),
    Metric("formation_rmse_m", "formation RMSE [cm]", "swarm", 100.0, "{:.1f}"),
    Metric("worst_formation_rmse_m", "worst follower [cm]", "swarm", 100.0, "{:.1f}"),
    Metric("height_rmse_m", "height RMSE [cm]", "swarm", 100.0, "{:.2f}"),
    Metric("control_effort", "effort [1e-3]", "swarm", 1000.0, "{:.2f}"),
    Metric("saturation_fraction", "saturation [%]", "swarm", 100.0, "{:.2f}"),
    Metric("return", "return", "swarm", 1.0, "{:.0f}", "high"),
    Metric("formation_rmse_qball_m", "quadrotors' formation RMSE [cm]", "types", 100.0, "{:.1f}"),
    Metric("crash_rate_qball", "quadrotors' crash rate", "types", 1.0, "{:.3f}"),
    Metric("formation_rmse_qbot_m", "ground robots' formation RMSE [cm]", "types", 100.0, "{:.2f}"),
    Metric("crash_rate_qbot", "ground robots' crash rate", "types", 1.0, "{:.3f}"),
    Metric("detection_delay_s", "detection delay [s]", "observer", 1.0, "{:.2f}", per_onset=True, conditional=True),
    Metric("detected", "detected", "observer", 1.0, "{:.2f}", "high", per_onset=True),
    Metric("isolated", "isolated", "observer", 1.0, "{:.2f}", "high", per_onset=True),
    Metric("estimation_rmse", "effectiveness RMSE", "observer", 1.0, "{:.3f}", per_onset=True),
    Metric("false_alarms_per_motor_min", "false alarms [1/motor-min]", "observer", 1.0, "{:.3f}"),
    Metric("false_alarm_time_fraction", "healthy time flagged [%]", "observer", 100.0, "{:.2f}"),
)
"""The benchmark's columns, in table order."""
GROUPS = {
    "fault": "after each fault onset, faulty followers (to the next onset or the end)",
    "swarm": "swarm (every follower; RMSEs over t >= 5 s while flying; height and motor columns: quadrotors)",
    "types": "by follower type (a mixed formation: Qball-X4 quadrotors, Qbot 2 ground robots; t >= 5 s)",
    "observer": "fault detection and estimation (policies with a fault estimator)",
}
"""The tables, ``group: title``."""


def metric_id(m: Metric) -> str:
    """``group.key``: the metric's name in ``summary.csv`` and the summaries."""
    return f"{m.group}.{m.key}"


def episode_value(ep: dict, metric: Metric) -> float:
    """One episode's value of ``metric``: the swarm value, or the mean over the episode's onset records (NaN
    where there is none: no onset, or undefined for each, e.g. a recovery time where none recovered)."""
    if not metric.per_onset:
        v = ep.get(metric.key)
        return math.nan if v is None else float(v)
    vals = [o.get(metric.key) for o in ep["onsets"]]
    vals = [float(v) for v in vals if v is not None and not (isinstance(v, float) and math.isnan(v))]
    return float(np.mean(vals)) if vals else math.nan
