"""RunSeries: one typed value for a run's time series (issue 11). Its shapes are checked naming
the field, it goes to and from timeseries.npz exactly with the keys run folders have always held,
and the files of older versions (no optional series, an empty outer series saved as (0,)) load."""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

from groundstation.run_series import OPTIONAL, OuterRecorder, RunSeries
from slungload.mission import load_mission
from slungload.run_folder import load_series
from slungload.runner import run_mission

T, M, K = 11, 3, 4

# the keys of a run folder's timeseries.npz written by the in-process runner, in their order
RUNNER_KEYS = ["time_s", "uav_position_ned_m", "uav_velocity_ned_m_s", "uav_quat_wxyz",
               "payload_position_ned_m", "payload_velocity_ned_m_s", "wire_tension_n",
               "outer_time_s", "outer_payload_ne_m", "outer_reference_ne_m", "outer_l_m",
               "outer_uav_reference_ne_m", "outer_uav_ne_m", "mpc_status", "mpc_solve_time_s"]
# ... and by the ground station
GCS_KEYS = [k for k in RUNNER_KEYS if k not in OPTIONAL]


def _arrays(optional: bool = True, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    d = {
        "time_s": np.arange(T) * 0.01,
        "uav_position_ned_m": rng.normal(size=(T, M, 3)),
        "uav_velocity_ned_m_s": rng.normal(size=(T, M, 3)),
        "uav_quat_wxyz": rng.normal(size=(T, M, 4)),
        "payload_position_ned_m": rng.normal(size=(T, 3)),
        "payload_velocity_ned_m_s": rng.normal(size=(T, 3)),
        "wire_tension_n": rng.uniform(0.0, 3.0, size=(T, M)),
        "outer_time_s": np.arange(K) * 0.5,
        "outer_payload_ne_m": rng.normal(size=(K, 2)),
        "outer_reference_ne_m": rng.normal(size=(K, 2)),
        "outer_l_m": rng.uniform(3.0, 5.0, size=K),
        "outer_uav_reference_ne_m": rng.normal(size=(K, M, 2)),
        "outer_uav_ne_m": np.where(rng.uniform(size=(K, M, 2)) < 0.2, np.nan,
                                   rng.normal(size=(K, M, 2))),
        "mpc_status": rng.integers(0, 3, size=(K, M)).astype(np.int8),
        "mpc_solve_time_s": rng.uniform(1e-4, 1e-2, size=(K, M)),
    }
    return d if optional else {k: v for k, v in d.items() if k not in OPTIONAL}


def _assert_same(got: dict, want: dict) -> None:
    assert list(got) == list(want)
    for k in want:
        assert got[k].dtype == want[k].dtype and got[k].shape == want[k].shape, k
        assert np.array_equal(got[k], want[k], equal_nan=True), k


@pytest.mark.parametrize(("field", "shape"), [
    ("time_s", (T, 1)),
    ("uav_position_ned_m", (T, M, 2)),
    ("uav_velocity_ned_m_s", (T + 1, M, 3)),
    ("uav_quat_wxyz", (T, M, 3)),
    ("payload_position_ned_m", (T - 1, 3)),
    ("wire_tension_n", (T, M + 1)),
    ("outer_payload_ne_m", (K + 1, 2)),
    ("outer_l_m", (K, 1)),
    ("outer_uav_reference_ne_m", (K, M - 1, 2)),
    ("outer_uav_ne_m", (K, M, 3)),
    ("mpc_status", (K, M + 1)),
    ("mpc_solve_time_s", (K - 1, M)),
])
def test_a_series_of_the_wrong_shape_is_refused_naming_the_field(field, shape):
    d = _arrays()
    d[field] = np.zeros(shape)
    with pytest.raises(ValueError, match=rf"RunSeries\.{field} has shape \({shape[0]},"):
        RunSeries(**d)


def test_the_sizes_are_named_in_the_error():
    d = _arrays()
    d["wire_tension_n"] = np.zeros((T, M + 1))
    with pytest.raises(ValueError, match=rf"expected \(T, M\) \(T = {T}, M = {M}.*axis 1 is "
                                         rf"{M + 1}, not {M}"):
        RunSeries(**d)


def test_only_the_optional_series_may_be_left_out():
    series = RunSeries(**_arrays(optional=False))
    assert all(getattr(series, k) is None for k in OPTIONAL)
    d = _arrays()
    d["outer_l_m"] = None
    with pytest.raises(ValueError, match=r"RunSeries\.outer_l_m is None"):
        RunSeries(**d)
    del d["outer_l_m"]
    with pytest.raises(TypeError, match="outer_l_m"):
        RunSeries(**d)


@pytest.mark.parametrize("optional", [True, False], ids=["in-process", "ground station"])
def test_to_arrays_and_back_through_an_npz_is_exact(tmp_path, optional):
    d = _arrays(optional)
    series = RunSeries(**d)
    assert list(series.to_arrays()) == (RUNNER_KEYS if optional else GCS_KEYS)
    _assert_same(series.to_arrays(), d)
    np.savez_compressed(tmp_path / "s.npz", **series.to_arrays(), meta_mission=np.asarray("x"))
    with np.load(tmp_path / "s.npz") as npz:
        back = RunSeries.from_arrays(npz)  # meta_* is none of its business
    _assert_same(back.to_arrays(), d)
    assert (back.n_uavs, back.n_samples, back.n_outer) == (M, T, K)
    assert back.duration_s == pytest.approx((T - 1) * 0.01)


def test_an_older_run_folder_loads(tmp_path):
    """A ground-station run folder as written before RunSeries: no optional series, the meta,
    and (interrupted before its first outer instant) the outer series saved as (0,)."""
    d = _arrays(optional=False)
    for k in ("outer_time_s", "outer_payload_ne_m", "outer_reference_ne_m", "outer_l_m",
              "outer_uav_reference_ne_m", "outer_uav_ne_m"):
        d[k] = np.array([])
    np.savez_compressed(tmp_path / "timeseries.npz", **d, meta_mission=np.asarray("old"),
                        meta_uav_radius_m=np.asarray(0.3))
    series, meta = load_series(tmp_path)
    assert meta["mission"] == "old" and float(meta["uav_radius_m"]) == 0.3
    assert series.uav_velocity_ned_m_s is None and series.mpc_status is None
    assert series.n_outer == 0
    assert series.outer_payload_ne_m.shape == (0, 2)
    assert series.outer_uav_ne_m.shape == (0, M, 2)
    np.testing.assert_array_equal(series.wire_tension_n, d["wire_tension_n"])


def test_a_file_that_is_no_run_series_is_refused_naming_what_it_lacks(tmp_path):
    d = _arrays()
    del d["outer_reference_ne_m"], d["wire_tension_n"]
    np.savez(tmp_path / "timeseries.npz", **d)
    with pytest.raises(ValueError, match="no wire_tension_n, outer_reference_ne_m"):
        load_series(tmp_path)


def test_sampled_slack_counts_each_slack_sample_since_the_previous():
    d = _arrays(optional=False)
    d["time_s"] = np.array([0.0, 0.01, 0.02, 0.04, 0.05, 0.06, 0.07, 0.08, 0.09, 0.10, 0.11])
    d["wire_tension_n"] = np.ones((T, M))
    d["wire_tension_n"][3:5, 1] = 0.0  # slack over (0.02, 0.05]
    d["wire_tension_n"][0, 2] = 0.0  # the first sample counts from t = 0: nothing
    slack = RunSeries(**d).sampled_slack_time_s()
    np.testing.assert_allclose(slack, [0.0, 0.03, 0.0], atol=1e-15)
    # over a window: the part of each slack sample's interval inside it
    series = RunSeries(**d)
    np.testing.assert_allclose(series.sampled_slack_time_s(0.03, 0.2), [0.0, 0.02, 0.0],
                               atol=1e-15)  # 0.03 -> 0.04 and 0.04 -> 0.05
    np.testing.assert_allclose(series.sampled_slack_time_s(0.0, 0.04), [0.0, 0.02, 0.0],
                               atol=1e-15)
    np.testing.assert_allclose(series.sampled_slack_time_s(0.0, 0.045), [0.0, 0.025, 0.0],
                               atol=1e-15)
    np.testing.assert_allclose(series.sampled_slack_time_s(0.05, 0.2), [0.0, 0.0, 0.0])
    for split in (0.03, 0.04, 0.045, 0.2):  # windows that meet add up
        np.testing.assert_allclose(series.sampled_slack_time_s(0.0, split)
                                   + series.sampled_slack_time_s(split), slack, atol=1e-15)


def _waypoint(k: int) -> SimpleNamespace:
    return SimpleNamespace(load_ne_m=np.array([k, -k], dtype=float), l_m=4.0 + 0.1 * k,
                           uav_ne_m=np.full((M, 2), float(k)))


def test_the_outer_recorder_gives_the_outer_fields():
    rec = OuterRecorder(M)
    empty = rec.fields()
    assert empty["outer_payload_ne_m"].shape == (0, 2)
    assert empty["outer_uav_reference_ne_m"].shape == (0, M, 2)
    assert "mpc_status" not in empty  # none recorded: the ground station's case
    uav = np.zeros((M, 2))
    payload = np.zeros(2)
    for k in range(K):
        uav[:] = k
        payload[:] = 10.0 * k
        rec.record(0.5 * k, payload, _waypoint(k), uav)
        rec.record_mpc([k % 3] * M, [1e-3] * M)
    got = rec.fields()
    assert len(rec) == K
    np.testing.assert_array_equal(got["outer_time_s"], 0.5 * np.arange(K))
    # what was passed was copied: the caller's buffers changed after every instant
    np.testing.assert_array_equal(got["outer_payload_ne_m"][:, 0], 10.0 * np.arange(K))
    np.testing.assert_array_equal(got["outer_uav_ne_m"][:, 0, 0], np.arange(K))
    np.testing.assert_array_equal(got["outer_reference_ne_m"][:, 1], -np.arange(K))
    np.testing.assert_allclose(got["outer_l_m"], 4.0 + 0.1 * np.arange(K))
    assert got["mpc_status"].dtype == np.int8 and got["mpc_status"].shape == (K, M)
    series = RunSeries(**{k: v for k, v in _arrays(optional=False).items()
                          if not k.startswith("outer_")}, **got)
    assert series.n_outer == K
    rec.record(0.5 * K, payload, _waypoint(K), uav)  # an instant without its MPC solves
    with pytest.raises(ValueError, match="4 instants of MPC solves recorded for 5 outer"):
        rec.fields()


def test_the_runner_series_round_trips_with_the_keys_it_always_wrote():
    mission = load_mission("paper-obstacles")
    short = dataclasses.replace(mission, completion=dataclasses.replace(
        mission.completion, time_limit_s=2.0))
    series = run_mission(short).series
    assert list(series.to_arrays()) == RUNNER_KEYS
    assert series.n_outer == 5 and series.n_samples == 201 and series.n_uavs == 4
    _assert_same(RunSeries.from_arrays(series.to_arrays()).to_arrays(), series.to_arrays())
