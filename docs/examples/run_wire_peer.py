"""Run the bundled PI config with wire_peer.py as its controller: the bridge starts the
command line given, writes the run's credentials to its stdin and logs the run as usual.
Usage: python run_wire_peer.py [DURATION_S [LOG_DIR]]"""

import json
import sys
from pathlib import Path

from io_bridge.config.load import config_path
from io_bridge.run.controller import ControllerProcess
from io_bridge.run.launch import run

peer = Path(__file__).resolve().parent / "wire_peer.py"
duration = float(sys.argv[1]) if len(sys.argv) > 1 else 20.0
log_dir = sys.argv[2] if len(sys.argv) > 2 else "logs"


def command(config, rig, run_id, endpoint):
    """The controller's command line: any program that speaks the wire protocol."""
    return [sys.executable, str(peer), run_id, endpoint]


result = run(config_path("stewart_pi_traj1_ideal"), [f"run.duration={duration}", f"run.log_dir={json.dumps(log_dir)}"],
             controller=ControllerProcess(command))
sys.exit(0 if result.ok else 1)
