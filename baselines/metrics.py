"""Metrics of an episode :class:`~baselines.evaluate.Trace` (DESIGN.md section 5).

Swarm level: formation RMSE (``||(e_f, e_l)||``) and height RMSE over the evaluation window, crashes,
control effort and saturation, return, policy cost per agent-step. Per fault: peak formation and height
deviation after onset and the time to recover, attitude tracking error, and for policies with an observer
the detection delay, isolation and estimation error. Recovery: the error falls back below its threshold,
``max(floor, 2 x its RMSE over the 10 s before onset)`` with floors 2 cm (formation) and 3 mm (height), and
stays there for ``hold_s``.
"""

from __future__ import annotations

import math

import numpy as np

from .evaluate import Trace


def _recovery_time(t, err, t0, threshold, hold_s, window_end):
    """Seconds from ``t0`` until ``err`` is below ``threshold`` for ``hold_s`` (inf if never in the window)."""
    sel = (t >= t0) & (t <= window_end)
    ts, es = t[sel], err[sel]
    if ts.size == 0:
        return math.inf
    below = es <= threshold
    # the first index from which `below` holds for hold_s
    run_start = None
    for i in range(ts.size):
        if below[i]:
            if run_start is None:
                run_start = i
            if ts[i] - ts[run_start] >= hold_s:
                return float(ts[run_start] - t0)
        else:
            run_start = None
    return math.inf


def episode_metrics(tr: Trace, eval_start_s: float = 0.0, hold_s: float = 1.0) -> dict:
    """Metrics of one episode; the swarm-level ones over ``t >= eval_start_s``."""
    t = tr.time
    ev = t >= eval_start_s
    fe = tr.formation_error
    form = np.hypot(fe[..., 0], fe[..., 1])  # (T, N)
    height = np.abs(fe[..., 2])
    fmax = tr.config.vehicle.max_thrust
    hover = tr.config.vehicle.hover_thrust
    cmd = tr.command
    live = ~np.isnan(form)
    out: dict = {
        "scenario": tr.scenario,
        "policy": tr.policy,
        "seed": tr.seed,
        "steps": int(t.size),
        "formation_rmse_m": float(np.sqrt(np.nanmean(form[ev] ** 2))),
        "height_rmse_m": float(np.sqrt(np.nanmean(height[ev] ** 2))),
        "crashes": int(sum(s != "ok" for s in tr.status.values())),
        "collisions": int(sum(s == "collision" for s in tr.status.values())),
        "control_effort": float(np.nanmean(((cmd[ev] - hover) / fmax) ** 2)),
        "saturation_fraction": float(np.mean(((cmd[ev] <= 1e-6) | (cmd[ev] >= fmax - 1e-6))[live[ev]])),
        "return_per_agent": float(np.nansum(tr.reward) / len(tr.agents)),
        "act_us_per_agent_step": tr.act_us_per_agent_step,
        "status": dict(tr.status),
    }
    faults = []
    specs = sorted(tr.fault_specs, key=lambda s: s.onset_s)
    onsets = [s.onset_s for s in specs]
    has_observer = not np.all(np.isnan(tr.lam_hat))
    faulty_motors = {(s.vehicle, s.motor) for s in specs}
    for j, spec in enumerate(specs):
        v, m, t0 = spec.vehicle, spec.motor, spec.onset_s
        if t0 > t[-1]:
            continue
        t_next = onsets[j + 1] if j + 1 < len(onsets) else t[-1] + tr.dt
        window_end = min(t0 + 15.0, t[-1])
        pre = (t >= max(0.0, t0 - 10.0)) & (t < t0)
        pre_rms = float(np.sqrt(np.nanmean(form[pre, v] ** 2))) if pre.any() else 0.0
        pre_h = float(np.sqrt(np.nanmean(height[pre, v] ** 2))) if pre.any() else 0.0
        post = (t >= t0) & (t <= window_end)
        rec = {
            "vehicle": v,
            "motor": m,
            "kind": spec.kind,
            "onset_s": t0,
            "magnitude": spec.magnitude,
            "peak_formation_m": float(np.nanmax(form[post, v])) if post.any() else math.nan,
            "formation_recovery_s": _recovery_time(t, form[:, v], t0, max(0.02, 2 * pre_rms), hold_s, t_next),
            "peak_height_m": float(np.nanmax(height[post, v])) if post.any() else math.nan,
            "height_recovery_s": _recovery_time(t, height[:, v], t0, max(0.003, 2 * pre_h), hold_s, t_next),
        }
        if not np.all(np.isnan(tr.y_ref[:, v])):
            att_err = np.abs(tr.state[post, v, 6:8] - tr.y_ref[post, v, 1:3])
            rec["peak_roll_error_deg"] = float(np.degrees(np.nanmax(att_err[:, 0])))
            rec["peak_pitch_error_deg"] = float(np.degrees(np.nanmax(att_err[:, 1])))
        if has_observer:
            det = tr.detected[:, v, m]
            after = np.flatnonzero(det & (t >= t0))
            rec["detection_delay_s"] = float(t[after[0]] - t0) if after.size else math.inf
            est = (t >= t0 + 2.0) & (t < t_next)
            if est.any():
                err = tr.lam_hat[est, v, m] - tr.lam_true[est, v, m]
                rec["estimation_rmse"] = float(np.sqrt(np.nanmean(err**2)))
            # isolation: 3 s after onset, the flagged motors of this vehicle are exactly its active faulty ones
            k3 = np.searchsorted(t, t0 + 3.0)
            if k3 < t.size:
                active = {s.motor for s in specs if s.vehicle == v and s.onset_s <= t[k3]}
                flagged = set(np.flatnonzero(tr.detected[k3, v]).tolist())
                rec["isolated"] = flagged == active
        faults.append(rec)
    out["faults"] = faults
    if has_observer:
        false_alarms = 0
        for v in range(len(tr.agents)):
            for m in range(4):
                det = tr.detected[:, v, m]
                onset = min((s.onset_s for s in specs if (s.vehicle, s.motor) == (v, m)), default=math.inf)
                if (v, m) not in faulty_motors:
                    false_alarms += int(det.any())
                else:
                    false_alarms += int((det & (t < onset)).any())
        out["false_alarms"] = false_alarms
    return out
