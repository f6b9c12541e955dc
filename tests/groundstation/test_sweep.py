"""The disturbance sweep (issue 7): grids, the two backends giving one result, a killed worker,
an interrupted and resumed sweep, and the tables redrawn from saved results."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.toml_io import dump_toml
from slungload.cli import main
from slungload.mission import load_mission, mission_to_toml, parse_mission
from slungload.runner import run_mission
from slungload.sweep.driver import report_sweep, run_sweep
from slungload.sweep.errors import SweepError
from slungload.sweep.grid import load_grid, parse_grid
from slungload.sweep.plan import plan_sweep
from slungload.sweep.tables import write_tables

# Short klausen-circle runs (6 s of reference, ~1 s wall): the gust front arrives at 2 s.
SHORT = """
mission = "klausen-circle"
[set]
trajectory.cruise_s = 0.0
trajectory.accelerate_s = 3.0
trajectory.decelerate_s = 3.0
atmosphere.gust.start_s = 2.0
[axes]
atmosphere.turbulence.w20_m_s = [0.0, 5.0]
atmosphere.gust.amplitude_ned_m_s = [[1.0, 1.0, 0.0], [3.0, 3.0, 0.0]]
"""

# Longer runs (72 s of reference, ~1.2 s wall each), so a worker can be killed inside one.
SLOW = """
mission = "klausen-circle"
[set]
trajectory.cruise_s = 60.0
trajectory.accelerate_s = 6.0
trajectory.decelerate_s = 6.0
[axes]
atmosphere.turbulence.w20_m_s = [0.0, 2.5, 5.0]
"""


def _grid(tmp_path: Path, text: str, name: str = "grid.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _records(out: Path) -> dict[str, dict]:
    return {p.stem: json.loads(p.read_text()) for p in sorted((out / "runs").glob("*.json"))}


def _metrics_without_wall_time(record: dict) -> dict:
    m = dict(record["metrics"])
    m.pop("wall_time_s")
    return m


@pytest.fixture(scope="module")
def pool_sweep(tmp_path_factory) -> Path:
    """The short 2x2 grid, 2 seeds, on the local process pool."""
    tmp = tmp_path_factory.mktemp("pool")
    grid = load_grid(str(_grid(tmp, SHORT)))
    out = tmp / "sweep"
    summary = run_sweep(plan_sweep("klausen-circle", grid, seeds=2), out, workers=2)
    assert summary.done == 8 and not summary.failed
    return out


# -- grids --------------------------------------------------------------------------------------
def test_paper_grid_is_the_papers_tables_and_derives_delta_from_the_wider_w():
    plan = plan_sweep("paper-obstacles", load_grid("paper"), seeds=3)
    assert len(plan.cells["table1"]) == 25 and len(plan.cells["table2"]) == 3
    assert len(plan.runs) == 28 * 3 and plan.seeds == (0, 1, 2)
    assert len({r.run_id for r in plan.runs}) == len(plan.runs)
    # every cell carries the paper's value; the paper fails exactly three cells of Table 1
    t1 = plan.cells["table1"]
    assert all(c["paper"] is not None for c in t1 + plan.cells["table2"])
    failed = {(c["condition"]["atmosphere.turbulence.w20_m_s"],
               tuple(c["condition"]["atmosphere.gust.amplitude_ned_m_s"]))
              for c in t1 if not c["paper"]["completed"]}
    assert failed == {(7.5, (3.0, 3.0, 0.0)), (10.0, (2.5, 2.5, 0.0)), (10.0, (3.0, 3.0, 0.0))}
    assert t1[0]["paper"] == {"completed": True, "e_mean_m": 0.35, "e_max_m": 1.12}
    # the runs' resolved missions: the swept values, the seed, and delta re-derived from W
    runs = {r.run_id: parse_mission(r.mission_toml) for r in plan.runs
            if r.run_id in ("table1-019-s1", "table2-000-s1")}
    a, b = runs["table1-019-s1"], runs["table2-000-s1"]
    for m in (a, b):
        assert m.atmosphere.turbulence.w20_m_s == 7.5
        assert m.atmosphere.gust.amplitude_ned_m_s == (3.0, 3.0, 0.0)
        assert m.seed == 1
    assert a.mpc.w_half_width == (0.01,) * 4 and b.mpc.w_half_width == (0.02,) * 4
    assert b.formation.safety_distance_m > a.formation.safety_distance_m
    base = load_mission("paper-obstacles")
    assert a.formation.safety_distance_m == base.formation.safety_distance_m


@pytest.mark.parametrize("axes, named", [
    ("planner.bta = [1e-3, 1e-5]", "planner.bta"),
    ("planner.beta = [1e-3, 2.0]", "planner.beta"),
    ("planner.cruise_speed_m_s = [2.0, \"fast\"]", "planner.cruise_speed_m_s"),
    ("atmosphere.turbulence.w20_m_s = [5.0, -1.0]", "turbulence.w20_m_s"),
    ("planner.beta.x = [1]", "planner.beta"),
    ("zones.7.radius_m = [5.0]", "zones.7"),
    ("planner.beta = 0.1", "planner.beta"),
    ("seed = [1, 2]", "--seeds"),
])
def test_a_bad_grid_is_refused_naming_the_field(tmp_path, axes, named):
    text = f'mission = "paper-obstacles"\n[axes]\n{axes}\n'
    with pytest.raises(SweepError, match=named.replace(".", r"\.")) as err:
        plan_sweep("paper-obstacles", load_grid(str(_grid(tmp_path, text))), seeds=1)
    assert "grid.toml" in str(err.value)


def test_the_command_line_names_a_bad_field_and_exits_2(tmp_path, capsys):
    grid = _grid(tmp_path, "[axes]\nplanner.bta = [1e-3]\n")
    assert main(["sweep", "--mission", "paper-obstacles", "--grid", str(grid),
                 "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "planner.bta is not a known field" in err
    assert not (tmp_path / "out").exists()


def test_grid_structure_errors():
    with pytest.raises(SweepError, match="not a grid key"):
        parse_grid("axis = 1\n", "g.toml")
    with pytest.raises(SweepError, match="given twice"):
        parse_grid("[[part]]\nname = 'a'\n[part.set]\n'planner.beta' = 0.1\n"
                   "[part.axes]\n'planner.beta' = [0.1]\n", "g.toml")
    with pytest.raises(SweepError, match="used by an earlier part"):
        parse_grid("[[part]]\nname = 'a'\n[[part]]\nname = 'a'\n", "g.toml")
    with pytest.raises(SweepError, match="paper"):
        parse_grid("[[part]]\nname = 'a'\npaper = 'table3'\n", "g.toml")


def test_quoted_and_nested_dotted_keys_are_the_same_axis():
    a = parse_grid('[axes]\n"planner.beta" = [0.1, 0.2]\n')
    b = parse_grid("[axes]\nplanner.beta = [0.1, 0.2]\n")
    c = parse_grid("[axes.planner]\nbeta = [0.1, 0.2]\n")
    assert a.parts[0].axes == b.parts[0].axes == c.parts[0].axes == {"planner.beta": [0.1, 0.2]}
    assert [d["planner.beta"] for d in a.parts[0].conditions()] == [0.1, 0.2]


_keys = st.text(alphabet="abcxyz_-. \"\\é", min_size=1, max_size=6)
_scalars = (st.integers(-10**12, 10**12) | st.floats(allow_nan=False) | st.booleans()
            | st.text(max_size=8))
_values = st.recursive(_scalars, lambda inner: st.lists(inner, max_size=3), max_leaves=6)
_tables = st.recursive(
    st.dictionaries(_keys, _values, max_size=4),
    lambda inner: st.dictionaries(_keys, _values | inner | st.lists(inner, min_size=1,
                                                                     max_size=2), max_size=4),
    max_leaves=12)


@settings(max_examples=150, deadline=None)
@given(_tables)
def test_dump_toml_round_trips_through_tomllib(doc):
    assert tomllib.loads(dump_toml(doc)) == doc


def test_dump_toml_round_trips_the_builtin_missions():
    from importlib import resources

    for name in ("paper-obstacles", "klausen-circle"):
        text = resources.files("slungload.missions").joinpath(f"{name}.toml").read_text()
        doc = tomllib.loads(text)
        assert tomllib.loads(dump_toml(doc)) == doc
        assert (mission_to_toml(parse_mission(dump_toml(doc)))
                == mission_to_toml(load_mission(name)))


# -- backends -----------------------------------------------------------------------------------
def test_dask_cluster_and_local_pool_give_identical_results(tmp_path, pool_sweep):
    from distributed import LocalCluster

    grid = load_grid(str(_grid(tmp_path, SHORT)))
    plan = plan_sweep("klausen-circle", grid, seeds=2)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        summary = run_sweep(plan, tmp_path / "dask", scheduler=cluster.scheduler_address)
    assert summary.done == 8 and not summary.failed
    dask_runs, pool_runs = _records(tmp_path / "dask"), _records(pool_sweep)
    assert sorted(dask_runs) == sorted(pool_runs) == sorted(r.run_id for r in plan.runs)
    for rid, rec in pool_runs.items():
        other = dask_runs[rid]
        assert rec["status"] == other["status"] == "ok"
        assert rec["mission_toml"] == other["mission_toml"]
        assert _metrics_without_wall_time(rec) == _metrics_without_wall_time(other), rid
    # the runs differ where the grid says they do: turbulence changes the tracking error
    e = {rid: r["metrics"]["e_mean_m"] for rid, r in pool_runs.items()}
    assert e["sweep-000-s0"] != e["sweep-002-s0"]
    assert e["sweep-002-s0"] != e["sweep-002-s1"]  # another seed, another realisation
    # the two sets of workers were really different processes
    assert {r["worker"] for r in dask_runs.values()}.isdisjoint(
        {r["worker"] for r in pool_runs.values()})


def test_a_killed_worker_loses_only_its_run_which_is_retried_once(tmp_path):
    grid = load_grid(str(_grid(tmp_path, SLOW)))
    plan = plan_sweep("klausen-circle", grid, seeds=2)  # 6 runs
    out = tmp_path / "killed"
    state: dict = {"retry": None, "fail": None, "fail_pids": [], "snapshot": None}

    def progress(s):
        running = {rid: int(pid) for rid, pid in s.running.items()}
        if state["retry"] is None and s.done >= 1 and running:
            rid, pid = sorted(running.items())[0]
            state["retry"] = rid
            state["snapshot"] = {p.name: p.read_bytes() for p in (out / "runs").glob("*.json")}
            os.kill(pid, signal.SIGKILL)
        elif state["retry"] is not None and state["fail"] is None and s.done >= 3:
            others = sorted(r for r in running if r != state["retry"])
            if others:
                state["fail"] = others[0]
                state["fail_pids"].append(running[others[0]])
                os.kill(running[others[0]], signal.SIGKILL)
        elif (state["fail"] in running and len(state["fail_pids"]) == 1
              and running[state["fail"]] != state["fail_pids"][0]):
            state["fail_pids"].append(running[state["fail"]])  # its second attempt: kill again
            os.kill(running[state["fail"]], signal.SIGKILL)

    summary = run_sweep(plan, out, workers=2, progress=progress, tick_s=0.1)
    retry, fail = state["retry"], state["fail"]
    assert retry and fail and len(state["fail_pids"]) == 2
    assert summary.failed == (fail,)
    assert summary.done == 5
    recs = _records(out)
    assert len(recs) == 6
    assert recs[retry]["status"] == "ok" and recs[retry]["attempts"] == 2
    assert "killed by SIGKILL" in recs[retry]["errors"][0]
    assert recs[fail]["status"] == "failed" and recs[fail]["attempts"] == 2
    assert "killed by SIGKILL" in recs[fail]["error"] and len(recs[fail]["errors"]) == 2
    for rid, rec in recs.items():
        if rid not in (retry, fail):
            assert rec["status"] == "ok" and rec["attempts"] == 1, rid
    # nothing that had finished before the kill was lost or rewritten
    assert state["snapshot"]
    for name, content in state["snapshot"].items():
        assert (out / "runs" / name).read_bytes() == content
    # the retried run's result is the run's own (deterministic) result
    spec = next(r for r in plan.runs if r.run_id == retry)
    direct = run_mission(parse_mission(spec.mission_toml)).metrics.as_dict()
    direct.pop("wall_time_s")
    assert _metrics_without_wall_time(recs[retry]) == direct
    # the table reports the failed run
    md = (out / "sweep.md").read_text()
    assert "1 run failed" in md or "run failed (1 of" in md


def test_an_interrupted_sweep_resumes_without_rerunning_finished_runs(tmp_path):
    grid = _grid(tmp_path, SLOW)
    out = tmp_path / "sweep"
    cmd = [sys.executable, "-m", "slungload.cli", "sweep", "--grid", str(grid),
           "--seeds", "1", "--workers", "1", "--out", str(out)]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 600  # a wait on a condition: only a failing test waits long
    while not list((out / "runs").glob("*.json")):
        assert proc.poll() is None, proc.stderr.read()
        assert time.monotonic() < deadline, "no run finished"
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 130, err
    assert "continue with --resume" in err
    assert "done," in err and "running," in err and "failed," in err and "ETA" in err
    before = {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in (out / "runs").glob("*.json")}
    assert 1 <= len(before) < 3
    assert not (out / "sweep.md").exists()
    # the same folder without --resume is refused
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert again.returncode == 2 and "--resume" in again.stderr
    resumed = subprocess.run(cmd + ["--resume"], capture_output=True, text=True, timeout=900)
    assert resumed.returncode == 0, resumed.stderr
    assert f"{len(before)} already finished, {3 - len(before)} to fly" in resumed.stderr
    after = {p.name: (p.stat().st_mtime_ns, p.read_bytes()) for p in (out / "runs").glob("*.json")}
    assert len(after) == 3
    for name, stamp in before.items():
        assert after[name] == stamp, f"{name} was flown again"
    assert all(json.loads(c)["status"] == "ok" for _, c in after.values())
    assert resumed.stdout.split() == [str(out / f) for f in
                                      ("sweep.md", "sweep.csv", "sweep_e_mean.png")]


# -- tables -------------------------------------------------------------------------------------
def test_report_redraws_tables_and_figures_from_the_saved_results(pool_sweep):
    written = {p.name: p.read_bytes() for p in pool_sweep.iterdir() if p.is_file()
               and p.suffix in (".md", ".csv", ".png")}
    assert set(written) == {"sweep.md", "sweep.csv", "sweep_e_mean.png"}
    for name in written:
        (pool_sweep / name).unlink()
    assert main(["report", str(pool_sweep)]) == 0
    assert (pool_sweep / "sweep.md").read_bytes() == written["sweep.md"]
    assert (pool_sweep / "sweep.csv").read_bytes() == written["sweep.csv"]
    assert (pool_sweep / "sweep_e_mean.png").stat().st_size > 10_000
    # the tables come from the records: change one cell's saved results, and it shows
    for seed in (0, 1):
        path = pool_sweep / "runs" / f"sweep-003-s{seed}.json"
        rec = json.loads(path.read_text())
        rec["metrics"]["e_mean_m"] = 4.25 + seed * 0.5
        rec["metrics"]["e_max_m"] = 9.0
        path.write_text(json.dumps(rec))
    paths = report_sweep(pool_sweep)
    assert [p.name for p in paths] == ["sweep.md", "sweep.csv", "sweep_e_mean.png"]
    md = (pool_sweep / "sweep.md").read_text()
    assert "| 5 | " in md and "4.50 ± 0.35 / 9.00 ± 0.00" in md
    rows = (pool_sweep / "sweep.csv").read_text().splitlines()
    assert rows[4].startswith("sweep,3,5,\"[3, 3, 0]\",2,2,0,0,0,4.5000,0.3536,4.2500,4.7500,")
    with pytest.raises(SweepError, match="not a sweep folder"):
        report_sweep(pool_sweep / "runs")


def test_paper_tables_layout_counts_and_comparison(tmp_path):
    """Table rendering on made-up records: the paper's layout, "not completed (k of K seeds)",
    the paper's value beside ours, pending and failed runs."""
    plan = plan_sweep("paper-obstacles", load_grid("paper"), seeds=2)
    out = tmp_path / "sweep"
    (out / "runs").mkdir(parents=True)
    (out / "sweep.json").write_text(json.dumps(plan.manifest()))
    for r in plan.runs:
        w20 = r.condition["atmosphere.turbulence.w20_m_s"]
        gust = r.condition["atmosphere.gust.amplitude_ned_m_s"][0]
        if r.run_id == "table1-024-s1":
            continue  # pending
        completed = not (w20 == 10.0 and gust == 3.0 and r.seed == 0 and r.part == "table1")
        rec = {"id": r.run_id, "status": "ok", "mission_sha256": r.mission_sha256,
               "error": None,
               "metrics": {"completed": completed,
                           "failure_reason": None if completed else "tilt above 30 deg",
                           "e_mean_m": 0.3 + 0.01 * w20 + 0.001 * r.seed, "e_max_m": 1.0}}
        if r.run_id == "table2-000-s0":
            rec.update(status="failed", metrics=None, error="worker process 1 died (killed)")
        (out / "runs" / f"{r.run_id}.json").write_text(json.dumps(rec))
    paths = write_tables(out)
    assert [p.name for p in paths] == ["table1.md", "table1.csv", "table1_e_mean.png",
                                       "table2.md", "table2.csv", "table2_e_mean.png"]
    t1 = (out / "table1.md").read_text().splitlines()
    header = next(ln for ln in t1 if ln.startswith("| W20"))
    assert header == ("| W20 (m/s) \\ gust NED (m/s) | [1, 1, 0] | [1.5, 1.5, 0] | [2, 2, 0] "
                      "| [2.5, 2.5, 0] | [3, 3, 0] |")
    rows = [ln for ln in t1 if ln.startswith("| ") and not ln.startswith("| W20")]
    assert [r.split(" | ")[0] for r in rows] == ["| 0", "| 2.5", "| 5", "| 7.5", "| 10"]
    assert rows[0].split(" | ")[1] == "0.30 ± 0.00 / 1.00 ± 0.00 · paper 0.35 / 1.12"
    assert rows[3].split(" | ")[5].rstrip(" |") == "0.38 ± 0.00 / 1.00 ± 0.00 · paper not completed"
    assert rows[4].split(" | ")[5].startswith(
        "not completed (1 of 2 seeds) (1 pending) · paper not completed")
    assert "Completed for every seed: 24 of 25 cells (the paper completed 22 of its 25)." in t1
    assert "E_mean at or below the paper's (ours rounded to 0.01 m): 22 of the 22 cells" \
        in "\n".join(t1)
    assert "seed 0: tilt above 30 deg" in "\n".join(t1)
    t2 = (out / "table2.md").read_text().splitlines()
    rows2 = [ln for ln in t2 if ln.startswith("| ")]
    assert rows2[0] == "| W20 (m/s) \\ gust NED (m/s) | [2.5, 2.5, 0] | [3, 3, 0] |"
    assert rows2[1].startswith("| 7.5 |  | 0.38 / 1.00 (1 run failed) · paper 1.47 / 4.80")
    assert rows2[2].startswith("| 10 | 0.40 ± 0.00 / 1.00 ± 0.00 · paper 1.37 / 5.72 | ")
    csv_rows = (out / "table1.csv").read_text().splitlines()
    assert csv_rows[0].startswith("part,cell,atmosphere.turbulence.w20_m_s,"
                                  "atmosphere.gust.amplitude_ned_m_s,n_seeds")
    assert len(csv_rows) == 26


def _made_up_sweep(out: Path, grid_text: str, mission: str, not_completed: str) -> dict:
    """A sweep folder of made-up records (E_mean = 0.1 + 0.01 W20 + 0.001 seed), the run
    ``not_completed`` failing its mission; returns its manifest."""
    plan = plan_sweep(mission, parse_grid(grid_text, "grid.toml"), seeds=2)
    (out / "runs").mkdir(parents=True)
    manifest = plan.manifest()
    (out / "sweep.json").write_text(json.dumps(manifest))
    for r in plan.runs:
        completed = r.run_id != not_completed
        w20 = r.condition["atmosphere.turbulence.w20_m_s"]
        rec = {"id": r.run_id, "status": "ok", "mission_sha256": r.mission_sha256,
               "error": None,
               "metrics": {"completed": completed,
                           "failure_reason": None if completed else "tilt above 30 deg",
                           "e_mean_m": 0.1 + 0.01 * w20 + 0.001 * r.seed, "e_max_m": 1.0}}
        (out / "runs" / f"{r.run_id}.json").write_text(json.dumps(rec))
    return manifest


def test_a_one_axis_grid_draws_e_mean_as_a_line_over_its_values(tmp_path):
    """Issue 16: one swept field drew a heat map with an empty axis."""
    from slungload.sweep.tables import e_mean_figure, layout, summarise

    out = tmp_path / "sweep"
    manifest = _made_up_sweep(out, SLOW, "klausen-circle", not_completed="sweep-002-s0")
    assert (out / "sweep_e_mean.png") in write_tables(out)
    part = manifest["parts"][0]
    fig = e_mean_figure(manifest, part, layout(part, summarise(out, manifest)["sweep"]))
    ax = fig.axes[0]
    assert not ax.images and len(fig.axes) == 1  # no heat map, no colour bar
    ours = next(ln for ln in ax.get_lines() if ln.get_marker() == "o")
    assert ours.get_xdata().tolist() == [0.0, 2.5]  # W20 = 5: not completed by seed 0
    assert ours.get_ydata() == pytest.approx([0.1005, 0.1255])
    assert [t.get_text() for t in ax.get_xticklabels()] == ["0", "2.5", "5"]
    assert ax.get_xlabel() == "W20 (m/s)" and ax.get_ylabel() == "E_mean (m)"
    assert "n.c. 1/2" in [t.get_text() for t in ax.texts]


def test_two_axes_still_draw_a_heat_map(tmp_path):
    from slungload.sweep.tables import e_mean_figure, layout, summarise

    out = tmp_path / "sweep"
    manifest = _made_up_sweep(out, SHORT, "klausen-circle", not_completed="")
    part = manifest["parts"][0]
    fig = e_mean_figure(manifest, part, layout(part, summarise(out, manifest)["sweep"]))
    assert len(fig.axes[0].images) == 1


def _indented_block(text: str, first: str) -> str:
    """The indented (or fenced) TOML example that begins with the line ``first``."""
    lines = text.splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.strip().startswith(first))
    block = []
    for ln in lines[start:]:
        if not ln.strip() or ln.startswith("```"):
            break
        block.append(ln.strip())
    return "\n".join(block)


def test_the_grid_format_in_sweep_help_and_the_readme_is_a_grid_that_plans():
    """`sweep --help` and the README show the grid format with an example, and the example is
    a real grid: 6 cells of paper-obstacles."""
    root = Path(__file__).resolve().parents[2]
    help_text = subprocess.run([sys.executable, "-m", "slungload.cli", "sweep", "--help"],
                               capture_output=True, text=True, timeout=120, cwd=root,
                               env=dict(os.environ, PYTHONPATH=str(root))).stdout
    readme = (root / "README.md").read_text()
    for where, text in (("sweep --help", help_text), ("README.md", readme)):
        example = _indented_block(text, 'mission = "paper-obstacles"')
        assert "[axes]" in example and "[set]" in example, where
        grid = parse_grid(example, where)
        plan = plan_sweep(grid.mission, grid, seeds=1)
        assert len(plan.runs) == 6, where
    assert "[[part]]" in help_text and "[[cells]]" in help_text
