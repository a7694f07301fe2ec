"""The benchmark: every policy on every scenario, paired and batched, with 95 % intervals over episodes.

    python -m baselines.evaluate --policies smo_ftc nominal pid oracle_ftc ppo ppo=runs/x \\
        --scenarios paper_single_fault severe_faults --episodes 100 --seed 0 --out results/bench [--workers 2]

Episode ``k`` of every scenario is seeded ``seed + k`` for *every* policy: identical fault schedule, parameter
draw, start jitter, wind, turbulence, sensor noise and packet losses (each env draws them from its own streams,
independently of the actions; ``swarm_env.rng``). The episodes of one (policy, scenario) are flown as batches
on the core (``baselines.batched_eval.run_batch``: one vec env of ``--chunk`` formations, the policy acting on
the (E x N) slot arrays). Jobs (policy, scenario, chunk of seeds) run in this process or over ``--workers``
processes; results do not depend on either.

Metrics (``baselines.metrics``, formulas in ``docs/metrics.md``): per faulty follower after each onset (peak
deviations, RMSE to the next onset or the end, recovery, crash), swarm level (crash rate by kind, formation RMSE
and the worst follower, effort, saturation, return), for policies with a fault estimator (detection delay,
isolation, estimation error, false alarms per healthy motor-minute) and the policy's compute per agent-step
after a warm-up. Each metric has one value per episode (the mean over the episode's faulty followers' onsets for
the per-onset ones); the tables show the mean over episodes and its 95 % percentile-bootstrap interval.

Writes into ``--out``: ``summary.md`` (a table per scenario and group, best non-privileged value in bold),
``summary.csv`` (long form: scenario, policy, metric, mean, low, high, n), ``episodes/<scenario>/<policy>.json``
(every episode's values and onset records), ``figures/*.png`` (bar charts with intervals, errors around the
onsets, top views) and ``run.json`` (arguments, versions, the list of files; written last). Every file is
written to a staging folder first and moved into place only when the whole run has finished, each by an
atomic rename: an interrupted run leaves the previous results untouched.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from ._cli import nonnegative_int, output_dir, positive_int

DEFAULT_SCENARIOS = ("paper_single_fault", "paper_dual_fault", "random_faults", "severe_faults")
DEFAULT_POLICIES = ("smo_ftc", "nominal", "pid", "oracle_ftc", "ppo", "ppo_residual")
TRACE_BEFORE_S, TRACE_AFTER_S = 2.0, 10.0
"""The window of the error-vs-time figures around each onset [s]."""
BOOTSTRAP_RESAMPLES = 2000


# ----------------------------------------------------------------------------------------------- policies
def policy_name(spec: str) -> str:
    """``name`` of ``name`` or ``name=PATH``."""
    return spec.split("=", 1)[0]


def make_policy(spec: str, venv):
    """The policy ``spec`` (a name in ``agents.POLICIES`` or ``name=RUN_PATH``) built for ``venv``."""
    import agents

    if "=" in spec:
        return agents.load(spec.split("=", 1)[1], venv)
    return agents.make(spec, venv)


def is_privileged(spec: str) -> bool:
    import agents

    return "=" not in spec and getattr(agents.POLICIES.get(spec), "privileged", False)


# ----------------------------------------------------------------------------------------------- jobs
@dataclass(frozen=True)
class Job:
    """Episodes ``first .. first + count - 1`` (seeds ``seed + first ..``) of ``policy`` on ``scenario``."""

    policy: str
    scenario: str
    first: int
    count: int
    seed: int
    threads: int | None = None


def run_job(job: Job, progress=None) -> dict:
    """Fly one job and reduce it to per-episode values, onset records, onset traces and (for the chunk holding
    episode 0) the top view of episode 0. Picklable in and out (runs in worker processes)."""
    from .batched_eval import run_batch

    res = run_batch(lambda v: make_policy(job.policy, v), job.scenario, job.count, seed=job.seed + job.first,
                    record=True, threads=job.threads, progress=progress)  # fmt: skip
    dt = res.dt
    before, after = round(TRACE_BEFORE_S / dt), round(TRACE_AFTER_S / dt)
    episodes, traces = [], {"formation": [], "height": []}
    T = res.series["flying"].shape[0]
    for e in range(job.count):
        swarm, onsets = res.episode_metrics(e)
        episodes.append({"episode": job.first + e, "seed": job.seed + job.first + e, **swarm, "onsets": onsets})
        for o in onsets:
            k0 = round(o["onset_s"] / dt) - 1  # the sample at t0 (t_k = (k + 1) dt)
            ks = np.arange(k0 - before, k0 + after + 1)
            ok = (ks >= 0) & (ks < T)
            for name in traces:
                row = np.full(ks.size, np.nan, np.float32)
                row[ok] = res.series[name][ks[ok], e, o["follower"]]
                traces[name].append(row)
    return {
        "job": asdict(job),
        "episodes": episodes,
        "traces": {k: np.array(v, np.float32).reshape(len(v), before + after + 1) for k, v in traces.items()},
        "top_view": res.top_view if job.first == 0 else None,
        "act_s": res.act_s, "act_agent_steps": res.act_agent_steps, "wall_s": res.wall_s,
        "agent_steps": res.agent_steps, "dt": dt,
    }  # fmt: skip


def plan(policies, scenarios, episodes: int, seed: int, chunk: int, threads: int | None = None) -> list[Job]:
    """The jobs of a run: every (policy, scenario) split into chunks of at most ``chunk`` episodes."""
    return [Job(p, s, first, min(chunk, episodes - first), seed, threads)
            for s in scenarios for p in policies for first in range(0, episodes, chunk)]  # fmt: skip


def _init_worker(threads: int) -> None:
    try:
        import torch

        torch.set_num_threads(threads)
    except ImportError:  # pragma: no cover - torch is a dependency
        pass


def run_jobs(jobs: list[Job], workers: int = 1, progress_bar: bool = True, engine: str = "process",
             address: str | None = None) -> list[dict]:  # fmt: skip
    """Run ``jobs`` here (``workers=1``), over ``workers`` spawned processes, or (``engine="ray"``) as Ray tasks on
    a local Ray or the cluster at ``address`` (``workers`` tasks at a time); results in job order."""
    from tqdm import tqdm

    if engine == "ray":
        return _run_ray(jobs, workers, progress_bar, address)

    total = sum(j.count for j in jobs)
    bar = tqdm(total=total, unit="episode", desc="evaluate", disable=not progress_bar, file=sys.stderr,
               smoothing=0.1)  # fmt: skip
    out: list[dict | None] = [None] * len(jobs)
    try:
        if workers == 1:
            for i, job in enumerate(jobs):
                done = [0]
                steps = _episode_steps(job.scenario)

                def progress(k, job=job, done=done, steps=steps):
                    frac = min(1.0, k / steps)
                    bar.update(job.count * frac - done[0])
                    done[0] = job.count * frac

                out[i] = run_job(job, progress)
                bar.update(job.count - done[0])
        else:
            import concurrent.futures as cf
            import multiprocessing as mp

            threads = max(1, (os.cpu_count() or 1) // workers)
            jobs = [Job(**{**asdict(j), "threads": threads}) for j in jobs]
            with cf.ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"), initializer=_init_worker,
                                        initargs=(threads,)) as pool:  # fmt: skip
                futures = {pool.submit(run_job, job): i for i, job in enumerate(jobs)}
                for fut in cf.as_completed(futures):
                    i = futures[fut]
                    out[i] = fut.result()
                    bar.update(jobs[i].count)
    finally:
        bar.close()
    return out  # type: ignore[return-value]


def _run_ray(jobs: list[Job], workers: int, progress_bar: bool, address: str | None) -> list[dict]:
    """The jobs as Ray tasks (one CPU each, at most ``workers`` in flight); needs ``pip install -e ".[rllib]"``."""
    import ray
    from tqdm import tqdm

    started = not ray.is_initialized()
    if started:
        if address:
            ray.init(address=address)
        else:
            ray.init(num_cpus=workers, include_dashboard=False, log_to_driver=False)
    try:
        remote = ray.remote(num_cpus=1)(_ray_job)
        jobs = [Job(**{**asdict(j), "threads": 1}) for j in jobs]
        bar = tqdm(total=sum(j.count for j in jobs), unit="episode", desc="evaluate (ray)", disable=not progress_bar,
                   file=sys.stderr)  # fmt: skip
        out: list[dict | None] = [None] * len(jobs)
        pending, queue = {}, list(enumerate(jobs))
        while queue or pending:
            while queue and len(pending) < workers:
                i, job = queue.pop(0)
                pending[remote.remote(job)] = i
            done, _ = ray.wait(list(pending), num_returns=1)
            for ref in done:
                i = pending.pop(ref)
                out[i] = ray.get(ref)
                bar.update(jobs[i].count)
        bar.close()
        return out  # type: ignore[return-value]
    finally:
        if started:
            ray.shutdown()


def _ray_job(job: Job) -> dict:
    _init_worker(1)
    return run_job(job)


def _episode_steps(scenario: str) -> int:
    from swarm_env.scenarios import make_scenario

    return make_scenario(scenario).episode_steps


# ----------------------------------------------------------------------------------------------- metrics
@dataclass(frozen=True)
class Metric:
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
    Metric("detection_delay_s", "detection delay [s]", "observer", 1.0, "{:.2f}", per_onset=True, conditional=True),
    Metric("detected", "detected", "observer", 1.0, "{:.2f}", "high", per_onset=True),
    Metric("isolated", "isolated", "observer", 1.0, "{:.2f}", "high", per_onset=True),
    Metric("estimation_rmse", "effectiveness RMSE", "observer", 1.0, "{:.3f}", per_onset=True),
    Metric("false_alarms_per_motor_min", "false alarms [1/motor-min]", "observer", 1.0, "{:.3f}"),
    Metric("false_alarm_time_fraction", "healthy time flagged [%]", "observer", 100.0, "{:.2f}"),
)
GROUPS = {
    "fault": "after each fault onset, faulty followers (to the next onset or the end)",
    "swarm": "swarm (every follower; RMSEs over t >= 5 s while flying)",
    "observer": "fault detection and estimation (policies with a fault estimator)",
}


def episode_values(ep: dict, metric: Metric) -> float:
    """One episode's value of ``metric``: the swarm value, or the mean over the episode's onset records (NaN
    where there is none: no onset, or undefined for each, e.g. a recovery time where none recovered)."""
    if not metric.per_onset:
        v = ep.get(metric.key)
        return math.nan if v is None else float(v)
    vals = [o.get(metric.key) for o in ep["onsets"]]
    vals = [float(v) for v in vals if v is not None and not (isinstance(v, float) and math.isnan(v))]
    return float(np.mean(vals)) if vals else math.nan


def bootstrap_ci(values, level: float = 0.95, resamples: int = BOOTSTRAP_RESAMPLES, seed: int = 0):
    """``(mean, low, high, n)``: the mean of the finite ``values`` and its percentile-bootstrap interval
    (``resamples`` resamples of the episodes, a fixed generator: reproducible). NaN for no values; a single
    value or zero spread collapses the interval to the mean."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return (math.nan, math.nan, math.nan, 0)
    m = float(v.mean())
    if v.size < 2 or np.all(v == v[0]):
        return (m, m, m, int(v.size))
    rng = np.random.default_rng(seed)
    means = v[rng.integers(0, v.size, size=(resamples, v.size))].mean(axis=1)
    lo, hi = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
    return (m, float(min(lo, m)), float(max(hi, m)), int(v.size))


def summarize(results: list[dict]) -> dict:
    """``{scenario: {policy: {"episodes": [...], "summary": {metric_id: (mean, lo, hi, n)}, ...}}}`` from the
    job results (chunks joined in episode order)."""
    table: dict = {}
    for r in results:
        j = r["job"]
        name = policy_name(j["policy"])
        cell = table.setdefault(j["scenario"], {}).setdefault(name, {
            "spec": j["policy"], "episodes": [], "traces": {"formation": [], "height": []}, "top_view": None,
            "act_s": 0.0, "act_agent_steps": 0, "wall_s": 0.0, "agent_steps": 0, "dt": r["dt"],
            "privileged": is_privileged(j["policy"]),
        })  # fmt: skip
        cell["episodes"].extend(r["episodes"])
        for k in cell["traces"]:
            cell["traces"][k].append(r["traces"][k])
        if r["top_view"] is not None:
            cell["top_view"] = r["top_view"]
        for k in ("act_s", "act_agent_steps", "wall_s", "agent_steps"):
            cell[k] += r[k]
    from swarm_env.dynamics import STATUS_NAMES

    for per in table.values():
        for cell in per.values():
            cell["episodes"].sort(key=lambda e: e["episode"])
            cell["traces"] = {k: np.concatenate(v) for k, v in cell["traces"].items()}
            cell["summary"] = {metric_id(m): bootstrap_ci([episode_values(e, m) for e in cell["episodes"]])
                               for m in METRICS}  # fmt: skip
            for kind in STATUS_NAMES[1:]:  # the crash kinds
                cell["summary"][f"swarm.crash_rate_{kind}"] = bootstrap_ci([e[f"crash_rate_{kind}"]
                                                                            for e in cell["episodes"]])  # fmt: skip
            us = 1e6 * cell["act_s"] / cell["act_agent_steps"] if cell["act_agent_steps"] else math.nan
            cell["summary"]["swarm.us_per_agent_step"] = (us, us, us, 1)
    return table


def metric_id(m: Metric) -> str:
    return f"{m.group}.{m.key}"


# ----------------------------------------------------------------------------------------------- the run
def evaluate(policies, scenarios, episodes: int, seed: int, out: Path, workers: int = 1, chunk: int = 100,
             figures: bool = True, progress_bar: bool = True, argv: list[str] | None = None, engine: str = "process",
             address: str | None = None) -> dict:  # fmt: skip
    """Run the benchmark and write its outputs into ``out`` (see the module docstring). Returns the summary."""
    from . import report

    t0 = time.perf_counter()
    jobs = plan(policies, scenarios, episodes, seed, chunk)
    results = run_jobs(jobs, workers, progress_bar, engine=engine, address=address)
    wall = time.perf_counter() - t0
    table = summarize(results)
    meta = {"argv": argv, "policies": list(policies), "scenarios": list(scenarios), "episodes": episodes,
            "seed": seed, "seeds": [seed, seed + episodes - 1], "workers": workers, "chunk": chunk, "engine": engine,
            "wall_s": wall, "interval": f"95 % percentile bootstrap over episodes ({BOOTSTRAP_RESAMPLES} resamples)",
            "versions": _versions()}  # fmt: skip
    staging = out / f".staging-{os.getpid()}-{int(time.time() * 1e3)}"
    staging.mkdir(parents=True)
    try:
        files = report.write_all(table, meta, staging, figures=figures)
        commit(staging, out, files, meta)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return table


def commit(staging: Path, out: Path, files: list[str], meta: dict) -> None:
    """Move the staged ``files`` (paths relative to ``staging``) into ``out``, each by an atomic rename, then
    write ``run.json`` (the manifest, also atomically) last."""
    for rel in files:
        dst = out / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        os.replace(staging / rel, dst)
    manifest = {**meta, "files": sorted(files), "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    tmp = out / f".run.json.{os.getpid()}.tmp"
    tmp.write_text(json.dumps(_json_safe(manifest), indent=1, allow_nan=False))
    os.replace(tmp, out / "run.json")


def _versions() -> dict:
    import importlib.metadata as md

    out = {"python": sys.version.split()[0]}
    for pkg in ("numpy", "numba", "scipy", "torch", "stable-baselines3", "gymnasium", "pettingzoo"):
        try:
            out[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            out[pkg] = None
    return out


def _json_safe(o):
    if isinstance(o, dict):
        return {str(k): _json_safe(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_json_safe(v) for v in o]
    if isinstance(o, (bool, np.bool_)):
        return bool(o)
    if isinstance(o, (int, np.integer)):
        return int(o)
    if isinstance(o, (float, np.floating)):
        return float(o) if math.isfinite(o) else None
    if isinstance(o, np.ndarray):
        return _json_safe(o.tolist())
    return o


# ----------------------------------------------------------------------------------------------- CLI
def add_arguments(ap: argparse.ArgumentParser, policies=DEFAULT_POLICIES, scenarios=DEFAULT_SCENARIOS,
                  episodes: int = 100, out: str = "results/benchmark") -> None:  # fmt: skip
    ap.add_argument(
        "--policies",
        nargs="+",
        default=list(policies),
        help="policy names (agents.POLICIES) or name=RUN_PATH (a baselines.train run or model .zip)",
    )
    ap.add_argument("--scenarios", nargs="+", default=list(scenarios), help="scenario names (swarm_env.scenarios())")
    ap.add_argument("--episodes", type=positive_int, default=episodes, help="episodes per policy and scenario")
    ap.add_argument("--seed", type=nonnegative_int, default=0, help="episode k is seeded seed + k")
    ap.add_argument("--out", type=output_dir, default=out, help="output folder (created if missing)")
    ap.add_argument("--workers", type=positive_int, default=1, help="processes (1: run here), or Ray tasks in flight")
    ap.add_argument(
        "--engine",
        choices=("process", "ray"),
        default="process",
        help="run the jobs in local processes, or as Ray tasks (pip install -e '.[rllib]')",
    )
    ap.add_argument("--address", default=None, help="with --engine ray: an existing Ray cluster (default: local)")
    ap.add_argument("--chunk", type=positive_int, default=100, help="episodes flown as one batch (one job)")
    ap.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")


def check_specs(ap: argparse.ArgumentParser, policies, scenarios) -> None:
    """Argparse errors for unknown policies or scenarios, missing run paths and repeated names (shared by the
    evaluation and comparison commands)."""
    import agents
    import swarm_env

    names = [policy_name(p) for p in policies]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        ap.error(f"policy names must be unique, {dup} repeat; rename one as NAME=RUN_PATH")
    for spec in policies:
        if "=" in spec:
            name, path = spec.split("=", 1)
            if not name or not Path(path).exists():
                ap.error(f"{spec!r}: no run at {path}; expected NAME=RUN_PATH with an existing run folder or "
                         f"model .zip")  # fmt: skip
        elif spec not in agents.POLICIES:
            ap.error(f"unknown policy {spec!r}; valid: {', '.join(agents.POLICIES)} or NAME=RUN_PATH")
    for s in scenarios:
        if s not in swarm_env.scenarios():
            ap.error(f"unknown scenario {s!r}; valid: {', '.join(swarm_env.scenarios())}")
    if len(set(scenarios)) != len(scenarios):
        ap.error("each scenario may be given once")


def validate(ap: argparse.ArgumentParser, args) -> None:
    """Reject bad arguments before any compute (argparse errors, exit status 2): unknown policies, scenarios or
    run paths, duplicate names, and policies that cannot be built for a scenario."""
    import swarm_env

    if args.engine == "ray":
        try:
            import ray  # noqa: F401
        except ImportError:
            ap.error("--engine ray needs Ray: pip install -e '.[rllib]'")
    elif args.address:
        ap.error("--address needs --engine ray")
    check_specs(ap, args.policies, args.scenarios)
    for s in args.scenarios:  # every policy must be buildable for every scenario (e.g. a model's action space)
        venv = swarm_env.vec_env(s, num_envs=1)
        for spec in args.policies:
            try:
                make_policy(spec, venv)
            except Exception as e:  # noqa: BLE001 - reported as a usage error before any compute
                ap.error(f"policy {spec!r} cannot fly scenario {s!r}: {type(e).__name__}: {e}")
        venv.close()


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(prog="python -m baselines.evaluate", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    add_arguments(ap)
    args = ap.parse_args(argv)
    validate(ap, args)
    table = evaluate(args.policies, args.scenarios, args.episodes, args.seed, args.out, args.workers, args.chunk,
                     figures=not args.no_figures, progress_bar=not args.no_progress,
                     argv=sys.argv[1:] if argv is None else list(argv), engine=args.engine,
                     address=args.address)  # fmt: skip
    print((args.out / "summary.md").read_text())
    print(f"wrote {args.out}/summary.md, summary.csv, episodes/, figures/, run.json")
    return table


if __name__ == "__main__":
    main()
