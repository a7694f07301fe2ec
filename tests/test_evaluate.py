"""The benchmark command (baselines.evaluate and its parts): pairing, batching invariance, rows that survive
crashes, the atomic output folder, workers that die with the parent, argument errors before compute, the moved
names, and the main job."""

from __future__ import annotations

import hashlib
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from _guards import HANG_GUARD_S

import agents
from agents.base import Policy
from baselines import evaluate as ev
from baselines import outputs, report, stats
from baselines.batched_eval import run_batch


def _disturbances(policy: str, **kw):
    """What the episode draws, recorded before every step: the per-step random numbers (sensor noise,
    turbulence, gates, packet drops), the turbulence state, the leader messages as received (drops, delays);
    the fault schedule in ``res.specs``."""
    rec = []

    def probe(sim, k):
        st = sim._streams
        rec.append(
            (
                hashlib.sha1(st.normals.tobytes() + st.uniforms.tobytes() + st.pos.tobytes()).hexdigest(),
                sim._turb_x.copy(),
                sim.leader_messages.copy(),
            )
        )

    res = run_batch(
        policy,
        "random_faults",
        3,
        seed=7,
        record=True,
        probe=probe,
        episode_seconds=8.0,
        comm_drop_prob=0.3,
        comm_delay_steps=2,
        **kw,
    )
    return res, rec


def test_every_policy_sees_the_same_episode():
    a, ra = _disturbances("smo_ftc")
    b, rb = _disturbances("pid")
    assert a.specs == b.specs and any(a.specs)  # the same faults (kind, motor, onset, magnitude) in every env
    assert len(ra) == len(rb) == 400
    np.testing.assert_array_equal(ra[0][1], rb[0][1])  # the turbulence state drawn at reset
    np.testing.assert_array_equal(a.series["flying"][0], b.series["flying"][0])
    for (ha, _, ma), (hb, _, mb) in zip(ra, rb, strict=True):
        assert ha == hb  # the draws driving noise, turbulence, gates and packet drops
        np.testing.assert_array_equal(ma, mb)  # the leader's messages as received: the same drops and delays
    # (the realised gust is the same frozen field seen at each vehicle's own airspeed, MIL-F-8785C: its filter
    # state follows the policies' speeds, docs/metrics.md)
    assert not np.array_equal(a.series["formation"], b.series["formation"])  # the policies do fly differently


def test_results_do_not_depend_on_chunking_or_workers():
    kw = dict(policies=["smo_ftc", "nominal"], scenarios=["random_faults"], episodes=4, seed=3)
    whole = ev.summarize(ev.run_jobs(ev.plan(**kw, chunk=4), progress_bar=False))
    split = ev.summarize(ev.run_jobs(ev.plan(**kw, chunk=1), workers=2, progress_bar=False))
    for p in ("smo_ftc", "nominal"):
        one, two = whole["random_faults"][p], split["random_faults"][p]
        assert json.dumps(outputs.json_safe(one["episodes"])) == json.dumps(outputs.json_safe(two["episodes"]))
        for key, ci in one["summary"].items():
            if key != "swarm.us_per_agent_step":
                np.testing.assert_array_equal(ci, two["summary"][key])
        np.testing.assert_array_equal(one["traces"]["height"], two["traces"]["height"])
        assert one["top_view"] is not None and np.array_equal(one["top_view"], two["top_view"], equal_nan=True)


class _CutAt(Policy):
    """The nominal cascade until ``cut_s``, then every motor off (the follower falls)."""

    cut_s = 0.0

    def __init__(self, env):
        super().__init__(env)
        self.inner = agents.make("nominal", env)
        self.k = 0

    def reset(self, seed=None, slots=None):
        super().reset(seed=seed, slots=slots)
        self.inner.reset(seed=seed, slots=slots)
        self.k = 0

    def act_array(self, obs, slots=None, truth=None):
        self.k += 1
        out = self.inner.act_array(obs, slots)
        return out if self.k * self.dt < self.cut_s else np.full_like(out, -1.0)


@pytest.fixture
def crashing_policies(monkeypatch):
    names = []
    for name, cut in (("cut_before", 20.0), ("cut_between", 40.0), ("cut_after", 60.0)):
        monkeypatch.setitem(agents.POLICIES, name, type(name, (_CutAt,), {"name": name, "cut_s": cut}))
        names.append(name)
    return names


def test_crashes_before_between_and_after_the_onsets_keep_their_rows(tmp_path, crashing_policies):
    table = ev.evaluate(
        ["smo_ftc", *crashing_policies], ["paper_dual_fault"], 2, 0, tmp_path, figures=False, progress_bar=False
    )
    per = table["paper_dual_fault"]
    md = (tmp_path / "summary.md").read_text()
    assert "episodes 0..1 of the test split, seed 0" in md  # the benchmark's episodes: the test split's
    episodes = [(e["episode"], e["split"], e["seed"]) for e in per["smo_ftc"]["episodes"]]
    assert episodes == [(0, "test", 0), (1, "test", 0)]
    for name in crashing_policies:
        assert f"| {name} |" in md
        assert per[name]["summary"]["swarm.crash_rate"][0] == 1.0
        onsets = [o for e in per[name]["episodes"] for o in e["onsets"]]
        assert len(onsets) == 2 * 2  # the two onsets of uav_0 in each episode are kept
    lost = [[o["lost_before"] for o in e["onsets"]] for e in per["cut_before"]["episodes"]]
    assert lost == [[True, True]] * 2
    crashed = [[o["crashed"] for o in e["onsets"]] for e in per["cut_between"]["episodes"]]
    assert crashed == [[True, None]] * 2  # falls between 35 s and 49 s: lost in the first window
    for e in per["cut_after"]["episodes"]:  # healthy through the first window, falls in the second
        first, second = e["onsets"]
        assert (first["crashed"], second["crashed"]) == (False, True)
        assert first["peak_height_m"] < 0.05 < 0.5 < second["peak_height_m"]
    assert per["cut_after"]["summary"]["fault.crashed"][0] == 0.5
    assert per["smo_ftc"]["summary"]["fault.crashed"][0] == 0.0
    csv = (tmp_path / "summary.csv").read_text()
    assert csv.count("cut_between,swarm.crash_rate,1.0") == 1
    doc = json.loads((tmp_path / "episodes/paper_dual_fault/cut_between.json").read_text())
    assert len(doc["episodes"]) == 2 and doc["summary"]["swarm.crash_rate"][0] == 1.0


def test_an_interrupted_run_leaves_the_previous_results(tmp_path, monkeypatch):
    args = (["nominal"], ["random_faults"], 2, 0, tmp_path)
    ev.evaluate(*args, figures=False, progress_bar=False)
    before = {p.relative_to(tmp_path): p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    assert {str(p) for p in before} >= {"summary.md", "summary.csv", "run.json", "episodes/random_faults/nominal.json"}
    real = report.write_all

    def interrupted(table, meta, folder, figures=True):
        real(table, meta, folder, figures)  # every file written into the staging folder, then ^C
        raise KeyboardInterrupt

    monkeypatch.setattr(report, "write_all", interrupted)
    with pytest.raises(KeyboardInterrupt):
        ev.evaluate(["nominal"], ["random_faults"], 3, 5, tmp_path, figures=False, progress_bar=False)
    after = {p.relative_to(tmp_path): p.read_bytes() for p in tmp_path.rglob("*") if p.is_file()}
    assert after == before  # nothing replaced
    assert not list(tmp_path.parent.glob(f".{tmp_path.name}.*"))  # no staging folder left behind
    manifest = json.loads((tmp_path / "run.json").read_text())
    assert manifest["episodes"] == 2 and "summary.md" in manifest["files"]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--episodes", "0"], "expected an integer >= 1"),
        (["--policies", "smo_ftc", "nope"], "unknown policy 'nope'"),
        (["--scenarios", "nowhere"], "unknown scenario 'nowhere'"),
        (["--policies", "smo_ftc", "smo_ftc=runs/x"], "must be unique"),
        (["--policies", "mine=/no/such/run"], "expected NAME=RUN_PATH"),
        (["--seed", "-1"], "expected an integer >= 0"),
        (["--workers", "0"], "expected an integer >= 1"),
    ],
)
def test_bad_arguments_are_rejected_before_any_compute(argv, message, capsys, monkeypatch, tmp_path):
    monkeypatch.setattr(ev, "run_jobs", lambda *a, **k: pytest.fail("computed before validating"))
    with pytest.raises(SystemExit) as exc:
        ev.main([*argv, "--out", str(tmp_path)])
    assert exc.value.code == 2 and message in capsys.readouterr().err


def test_out_pointing_at_a_file_is_an_argument_error(tmp_path, capsys):
    f = tmp_path / "file.txt"
    f.write_text("x")
    with pytest.raises(SystemExit) as exc:
        ev.main(["--out", str(f)])
    assert exc.value.code == 2 and "is not a folder" in capsys.readouterr().err


def test_rejected_calls_create_no_output_folder(tmp_path, capsys):
    out = tmp_path / "new" / "bench"
    for argv in (["--policies", "nope"], ["--episodes", "0"], ["--scenarios", "nowhere"]):
        with pytest.raises(SystemExit):
            ev.main([*argv, "--out", str(out)])
    assert not (tmp_path / "new").exists()


def test_a_folder_that_is_no_benchmark_output_is_not_replaced(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(SystemExit) as exc:
        ev.main(["--out", str(tmp_path)])
    assert exc.value.code == 2 and "no earlier benchmark output" in capsys.readouterr().err
    assert (tmp_path / "notes.txt").read_text() == "mine"


def _folder(path: Path, text: str) -> Path:
    (path / "episodes").mkdir(parents=True)
    (path / "summary.md").write_text(text)
    (path / "episodes" / "a.json").write_text(text)
    (path / "run.json").write_text("{}")
    return path


def _whole(path: Path) -> str:
    """The text of a folder made by :func:`_folder`, checked to be complete."""
    assert sorted(p.relative_to(path).as_posix() for p in path.rglob("*") if p.is_file()) == [
        "episodes/a.json",
        "run.json",
        "summary.md",
    ]
    text = (path / "summary.md").read_text()
    assert (path / "episodes" / "a.json").read_text() == text
    return text


@pytest.mark.parametrize("exchange", [True, False])
def test_the_output_folder_is_swapped_in_whole(tmp_path, monkeypatch, exchange):
    out = _folder(tmp_path / "out", "old")
    if not exchange:  # the two-rename fallback (no renameat2)
        monkeypatch.setattr(outputs, "_exchange", lambda a, b: False)
    elif sys.platform.startswith("linux"):  # the one-step exchange is available here
        a, b = tmp_path / "a", tmp_path / "b"
        a.mkdir(), b.mkdir()
        (a / "x").touch()
        assert outputs._exchange(a, b) and (b / "x").exists() and not (a / "x").exists()
        a.rmdir(), (b / "x").unlink(), b.rmdir()
    staging = _folder(outputs.staging_folder(out), "new")
    outputs.swap_in(staging, out)
    assert _whole(out) == "new" and sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_a_crash_between_the_steps_leaves_the_old_or_the_new_folder_whole(tmp_path, monkeypatch):
    out = _folder(tmp_path / "out", "old")
    # the exchange done, the old folder not yet removed: the new one is in place; the next run removes the old one
    monkeypatch.setattr(outputs.shutil, "rmtree", lambda p, **k: (_ for _ in ()).throw(KeyboardInterrupt))
    with pytest.raises(KeyboardInterrupt):
        outputs.swap_in(_folder(outputs.staging_folder(out), "new"), out)
    monkeypatch.undo()
    assert _whole(out) == "new"
    outputs.recover(out)
    assert _whole(out) == "new" and sorted(p.name for p in tmp_path.iterdir()) == ["out"]
    # the fallback, killed between its two renames: the old folder is whole under its .old name, put back
    monkeypatch.setattr(outputs, "_exchange", lambda a, b: False)
    real = os.rename

    def rename(a, b):
        real(a, b)
        if ".old-" in str(b):
            raise KeyboardInterrupt

    monkeypatch.setattr(outputs.os, "rename", rename)
    with pytest.raises(KeyboardInterrupt):
        outputs.swap_in(_folder(outputs.staging_folder(out), "newer"), out)
    monkeypatch.undo()
    assert not out.exists()
    outputs.recover(out)
    assert _whole(out) == "new" and sorted(p.name for p in tmp_path.iterdir()) == ["out"]


def test_stale_staging_folders_are_removed_and_live_ones_kept(tmp_path):
    out = _folder(tmp_path / "out", "old")
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    now = time.time_ns() // 1_000_000
    stale = tmp_path / f".out.staging-{dead.pid}-{now}"  # its process is gone
    reused = tmp_path / f".out.staging-{os.getppid()}-1000"  # made long before the live process of that id
    live = tmp_path / f".out.staging-{os.getppid()}-{now}"  # a run in flight
    other = tmp_path / f".other.staging-{dead.pid}-{now}"  # another output folder's
    for p in (stale, reused, live, other):
        p.mkdir()
    outputs.recover(out)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["out", live.name, other.name])
    assert _whole(out) == "old"


def _children(pid: int) -> set[int]:
    kids = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            kids.add(int(stat.parent.name))
    return kids


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _armed(pid: int) -> bool:
    """The worker runs its parent watchdog (baselines.jobs names the thread)."""
    try:
        return any((t / "comm").read_text().strip() == "parent-watchdog" for t in Path(f"/proc/{pid}/task").iterdir())
    except OSError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_workers_die_with_a_killed_parent(tmp_path):
    argv = "--policies smo_ftc nominal --scenarios severe_faults --episodes 4 --chunk 1 --workers 2 --no-figures"
    parent = subprocess.Popen(
        [sys.executable, "-m", "baselines.evaluate", *argv.split(), "--no-progress", "--out", str(tmp_path / "out")],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 300  # a loaded machine: the spawned workers import numba, torch, ...
        workers: list[int] = []
        while len(workers) < 2 and time.monotonic() < deadline:
            assert parent.poll() is None
            workers = [w for w in _children(parent.pid) if _armed(w)]
            time.sleep(0.2)
        assert len(workers) == 2  # both flying their first job (each job: one severe_faults episode, 60 s)
        os.kill(parent.pid, signal.SIGKILL)
        parent.wait()
        deadline = time.monotonic() + 5
        while any(_alive(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not [w for w in workers if _alive(w)]
    finally:
        if parent.poll() is None:
            parent.kill()
    assert not (tmp_path / "out").exists()  # killed before the end: nothing committed


def test_bootstrap_interval():
    m, lo, hi, n = stats.bootstrap_ci([0.0, 0.0, 1.0, 1.0, np.nan])
    assert (m, n) == (0.5, 4) and 0.0 <= lo < 0.5 < hi <= 1.0  # a rate's interval stays within [0, 1]
    assert stats.bootstrap_ci([2.0, 2.0]) == (2.0, 2.0, 2.0, 2)
    assert math.isnan(stats.bootstrap_ci([np.nan])[0])
    rng = np.random.default_rng(0)
    x = rng.normal(10.0, 1.0, 400)
    _, lo, hi, _ = stats.bootstrap_ci(x)
    half = 1.96 / math.sqrt(400)  # the normal-theory half width for sigma = 1
    assert hi - lo == pytest.approx(2 * half, rel=0.15)


def test_across_seeds_is_the_student_t_interval_of_the_seeds_means():
    m, lo, hi = stats.across_seeds([1.0, 2.0, 3.0, np.nan])
    half = 4.302652729911275 / math.sqrt(3)  # t(0.975, 2 dof) s / sqrt(n), s = 1
    assert m == 2.0 and lo == pytest.approx(2.0 - half) and hi == pytest.approx(2.0 + half)
    assert stats.across_seeds([5.0]) == (5.0, 5.0, 5.0)
    assert stats.across_seeds([0.0, 0.1, 0.5], bounds=(0.0, 1.0))[1] == 0.0  # a rate's interval stays in [0, 1]
    assert math.isnan(stats.across_seeds([])[0])


def test_compare_reports_a_recipe_across_its_seeds_within_each_metrics_range():
    """``baselines.compare`` with ``name=RUN_A,RUN_B,RUN_C``: each seed's row, and the recipe's row, the Student-t
    interval across the seeds' means, clipped where the metric ends (a rate to [0, 1], an RMSE to >= 0)."""
    from agents.learned import replicas
    from baselines.compare import compare

    runs = ",".join(str(p) for p in replicas("ppo"))
    res = compare(["smo_ftc", f"ppo={runs}"], ["nominal"], 3, 0, "smo_ftc")["scenarios"]["nominal"]
    members = res["ppo"]["seeds"]
    assert members == ["ppo[0]", "ppo[1]", "ppo[2]"]
    for key, bounds in (("crash_rate", (0.0, 1.0)), ("formation_rmse_m", (0.0, math.inf)), ("return", None)):
        means = [res[m]["summary"][key][0] for m in members]
        assert res["ppo"]["summary"][key] == stats.across_seeds(means, bounds=bounds), key
    assert res["ppo"]["summary"]["formation_rmse_m"][1] >= 0.0
    assert stats.across_seeds([0.01, 0.02, 0.09])[1] < 0.0  # unclipped, that spread's interval would go below 0


def test_moved_names_still_work_and_warn():
    from baselines import metrics, plan

    for old, new in (
        ("bootstrap_ci", stats.bootstrap_ci),
        ("METRICS", metrics.METRICS),
        ("GROUPS", metrics.GROUPS),
        ("metric_id", metrics.metric_id),
        ("episode_values", metrics.episode_value),
        ("_json_safe", outputs.json_safe),
        ("policy_name", plan.policy_name),
        ("TRACE_BEFORE_S", metrics.TRACE_BEFORE_S),
    ):
        with pytest.warns(DeprecationWarning, match=f"baselines.evaluate.{old} moved to baselines"):
            assert getattr(ev, old) is new
    with pytest.raises(AttributeError):
        ev.no_such_name  # noqa: B018
    assert ev.plan is plan.plan and ev.check_specs is plan.check_specs  # used by the callers: plain names


def test_main_job_writes_the_benchmark(tmp_path):
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "baselines.main",
            "--episodes",
            "2",
            "--policies",
            "smo_ftc",
            "nominal",
            "--scenarios",
            "paper_single_fault",
            "severe_faults",
            "--no-paper-figures",
            "--no-progress",
            "--out",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=HANG_GUARD_S,
        check=True,
    ).stdout
    assert "## paper_single_fault" in out and "## severe_faults" in out and "| smo_ftc |" in out
    assert "This run, smo_ftc, paper_single_fault" in out
    files = json.loads((tmp_path / "run.json").read_text())["files"]
    for f in (
        "summary.md",
        "summary.csv",
        "episodes/severe_faults/nominal.json",
        "figures/severe_faults_bars.png",
        "figures/severe_faults_onsets.png",
        "figures/paper_single_fault_top_view.png",
    ):
        assert f in files and (tmp_path / f).stat().st_size > 0
