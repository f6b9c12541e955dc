"""Ground station: plans the payload's reference and turns it into per-UAV way-points.

    mission (goal, zones, formation, delta from the onboard tube)
      -> obstacles: one r-edge polytope per zone around R + d_UAV + delta (14)
      -> planner, every dt: active edge per UAV and zone (15), solve (11)-(12) -> z_load, l
         for index t+N-1 (the first N-1 are the start; infeasible -> hold the last one)
      -> formation (9)/(10): M UAV way-points -> each onboard tube MPC's N-long buffer
      -> progress: is the payload reference still approaching the goal? -> mission metrics

Planning: `formation` (geometry (9)-(10) and bounds (13a)-(13b)), `obstacles` (no-fly zones,
polytopes, active edges, delta from the onboard tube), `planner` (the receding-horizon problem in
cvxpy + Clarabel, with an escape from local minima that the paper does not have), `progress`
(stall detection). Around them: `mission` (mission files), `reference_source` (planner or given
trajectory), `runner` (the whole system in one process), `run_series` (a run's time series as
one RunSeries, recorded at the outer instants by the OuterRecorder the runner and the ground
station share), `slack_time` (the ground station's count of each wire's slack time, from the
physics' reports), `metrics` (from a RunSeries), `figures`, `run_folder`.
The planning modules are plain library code: no sockets, no file I/O.
"""
