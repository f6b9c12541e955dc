"""The layers (README, "Layout"): imports run one way, checked by import-linter's contracts in
pyproject.toml; and the onboard process flies on a companion computer without the ground
station's planner, the web view or the figures."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_import_contracts_hold():
    exe = shutil.which("lint-imports") or str(Path(sys.executable).with_name("lint-imports"))
    proc = subprocess.run([exe], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-2000:]
    assert "0 broken" in proc.stdout


# what `slungload onboard --id 1` does up to its first step: the console script's parser, the
# mission file, the node with its socket, the warm-up of every compiled path (the MPC included)
ONBOARD_PROBE = """
import json, sys
from slungload.cli import build_parser
args = build_parser().parse_args(["onboard", "--id", "1"])
from slungload.mission import load_mission
from mavlink_fleet import contract, transport
from slungload.processes.onboard_node import OnboardNode
import slungload.processes.autopilot_link
m = load_mission(args.mission)
link = transport.Link(0, src_system=1, src_component=contract.COMP_ONBOARD)
node = OnboardNode(1, link, mpc=m.mpc, inner=m.inner, vehicle=m.world.vehicle,
                   gravity_m_s2=m.world.gravity_m_s2, altitude_m=m.flight.altitude_m,
                   physics_addr=("127.0.0.1", 9), gcs_addr=("127.0.0.1", 9))
node.warm_up()
link.close()
# (the console script registers every command, the web view's and the sweep's too, but their
# modules load what they need only when run)
banned = ("viser", "matplotlib", "dask", "groundstation.planner", "groundstation.reference_source",
          "slungload.runner", "slungload.figures", "web.app", "web.scene", "web.state")
found = sorted(n for n in sys.modules if any(n == b or n.startswith(b + ".") for b in banned))
print(json.dumps({"found": found, "cvxpy": "cvxpy" in sys.modules}))
"""


def test_the_onboard_process_needs_no_planner_viewer_or_figures():
    proc = subprocess.run([sys.executable, "-c", ONBOARD_PROBE], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    got = json.loads(proc.stdout.strip().splitlines()[-1])
    assert got["found"] == [], got["found"]
    assert got["cvxpy"]  # the probe did build the MPC (cvxpy compiles it): it ran the real path
