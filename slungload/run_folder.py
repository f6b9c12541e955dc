"""A run folder: metrics.json, timeseries.npz, the resolved mission.toml, figures (PNG); each file
written whole or not at all (``atomic_file``), the data before the figures."""

from __future__ import annotations

import json
import threading
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from groundstation.run_series import RunSeries
from slungload import atomic_file
from slungload.figures import BETA_MEANING, draw_run, reference_paths_figure, save_figure
from slungload.mission import Mission, load_mission, mission_to_toml

BETA_STUDY_NAME = "beta_study.png"


def run_meta(mission: Mission) -> dict:
    """What the figures need besides the time series (stored in the npz too)."""
    return {
        "mission": mission.name,
        "uav_radius_m": mission.world.vehicle.radius_m,
        "safety_distance_m": mission.formation.safety_distance_m,
        "zone_centre_ne_m": np.array([z.centre_ne_m for z in mission.zones]).reshape(-1, 2),
        "zone_radius_m": np.array([z.radius_m for z in mission.zones]),
        "goal_ne_m": np.asarray(mission.goal_ne_m, dtype=float),
    }


def write_run(out_dir: Path, mission: Mission, metrics: dict, series: RunSeries,
              extra: dict | None = None, beta: BetaPathsAhead | None = None) -> Path:
    """Write the run folder; ``beta``: the beta study's paths begun ahead (else planned here)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    meta = run_meta(mission)
    atomic_file.write_text(out / "mission.toml", mission_to_toml(mission))
    with atomic_file.replacing(out / "timeseries.npz") as tmp:
        np.savez_compressed(tmp, **series.to_arrays(),
                            **{f"meta_{k}": np.asarray(v) for k, v in meta.items()})
    doc = dict(metrics)
    if extra:
        doc["extra"] = extra
    atomic_file.write_text(out / "metrics.json", json.dumps(doc, indent=2) + "\n")
    draw_figures(out, mission, series, meta, beta=beta)
    return out


def draw_figures(out_dir: Path, mission: Mission, series: RunSeries, meta: dict,
                 beta: BetaPathsAhead | None = None) -> list[Path]:
    """Every figure of a run folder: ``draw_run``'s and, with a planner, the beta study; the
    one list both a flight and ``slungload report`` draw, so report redraws all of them."""
    paths = draw_run(series, meta, Path(out_dir))
    if mission.planner is not None:
        paths.append(draw_beta_study(mission, Path(out_dir) / BETA_STUDY_NAME,
                                     paths=beta.result() if beta is not None else None))
    return paths


def beta_paths(mission: Mission, betas=(1e-3, 1e-5)) -> dict[str, np.ndarray]:
    """The planner's payload reference path alone for each beta (it depends on nothing else)."""
    import dataclasses

    from groundstation.planner import ReferencePlanner

    paths = {}
    for beta in betas:
        params = dataclasses.replace(mission.planner, beta=beta)
        planner = ReferencePlanner(params, mission.formation, mission.zones,
                                   start_ne_m=mission.flight.start_ne_m,
                                   start_l_m=mission.flight.start_l_m)
        path, _ = planner.plan_path(int(mission.completion.time_limit_s / params.dt_s))
        paths[f"beta = {beta:g}"] = path
    return paths


class BetaPathsAhead:
    """``beta_paths(mission)`` planned in a background thread from the start of a flight, so a
    ground station whose physics died writes its run folder seconds sooner (issue 12: the GCS
    exits within 5 s; planning the two paths took 0.4-0.8 s of the ~2 s write). An error in
    the thread is raised again by ``result``."""

    def __init__(self, mission: Mission) -> None:
        self._mission = mission
        self._paths: dict[str, np.ndarray] | None = None
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._plan, name="beta-study", daemon=True)
        self._thread.start()

    def _plan(self) -> None:
        try:
            self._paths = beta_paths(self._mission)
        except BaseException as err:  # noqa: BLE001 - handed to the caller of result()
            self._error = err

    def result(self) -> dict[str, np.ndarray]:
        """The paths, waiting for the thread if it is still planning."""
        self._thread.join()
        if self._error is not None:
            raise self._error
        assert self._paths is not None
        return self._paths


def beta_study_figure(mission: Mission, paths: dict[str, np.ndarray]) -> Figure:
    """Figure 7 of the paper: the planner's reference paths for each beta over the zones."""
    zones = [(np.asarray(z.centre_ne_m), z.radius_m) for z in mission.zones]
    return reference_paths_figure(
        paths, zones, mission.world.vehicle.radius_m, mission.formation.safety_distance_m,
        f"{mission.name}: the planner's payload reference path\n"
        "for two weights beta (paper Fig. 7)", legend_title=BETA_MEANING)


def draw_beta_study(mission: Mission, out: Path,
                    paths: dict[str, np.ndarray] | None = None) -> Path:
    """``beta_study_figure`` for beta = 1e-3 and 1e-5 saved to ``out`` (``paths``:
    ``beta_paths(mission)`` if already planned)."""
    return save_figure(beta_study_figure(mission, paths if paths is not None
                                         else beta_paths(mission)), Path(out))


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    """Every array of an .npz, or a ValueError naming the file and what is wrong with it (a
    truncated zip, a member cut short, something that is no .npz at all) instead of zipfile's
    or numpy's own words (numpy's refusal of a non-zip speaks of unpickling)."""
    import zipfile
    import zlib

    if not zipfile.is_zipfile(path):  # numpy would try it as a pickle
        raise ValueError(f"{path} is not a readable timeseries.npz: not a whole zip archive "
                         f"(no zip directory at its end, {path.stat().st_size} bytes: cut short, "
                         "or not an .npz); fly the run again or restore the file")
    try:
        with np.load(path, allow_pickle=False) as npz:
            return {k: npz[k] for k in npz.files}
    except (OSError, ValueError, EOFError, KeyError, zipfile.BadZipFile, zlib.error) as exc:
        raise ValueError(f"{path} is not a readable timeseries.npz: {type(exc).__name__}: "
                         f"{exc} (truncated or corrupt?); fly the run again or restore the "
                         "file") from None


def load_series(run_dir: Path) -> tuple[RunSeries, dict]:
    """(series, meta) of a run folder's timeseries.npz."""
    path = Path(run_dir) / "timeseries.npz"
    if not Path(run_dir).exists():
        raise ValueError(f"{run_dir}: no such folder")
    if not Path(run_dir).is_dir():
        raise ValueError(f"{run_dir} is a file, not a run folder")
    if not path.is_file():
        raise ValueError(f"{run_dir} holds no timeseries.npz (not a run folder)")
    arrays = _read_npz(path)
    try:
        series = RunSeries.from_arrays(arrays)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from exc
    meta = {k[5:]: v for k, v in arrays.items() if k.startswith("meta_")}
    meta = {k: (str(v) if v.dtype.kind in "US" else v) for k, v in meta.items()}
    return series, meta


def redraw(run_dir: Path) -> list[Path]:
    """Draw every figure of a run folder again from its timeseries.npz and mission.toml (the
    beta study needs the mission's planner and zones); return their paths."""
    run_dir = Path(run_dir)
    series, meta = load_series(run_dir)
    mission_path = run_dir / "mission.toml"
    if not mission_path.is_file():
        raise ValueError(f"{run_dir} holds no mission.toml (not a run folder)")
    return draw_figures(run_dir, load_mission(str(mission_path)), series, meta)
