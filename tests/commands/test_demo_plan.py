"""scripts/demo_plan.py (what demo.sh prints before it starts) runs against today's library:
it names the three steps and gives an estimate from a sweep timed on this machine."""

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_demo_plan_prints_steps_and_an_estimate():
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "demo_plan.py"), "--sequences", "1", "--size",
                        "640x360", "--sequence-length", "10"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    out = r.stdout
    assert "10 frames at 640x360" in out and "composite 10 frames" in out, out
    m = re.search(r"openvino: ([0-9.]+) s per frame on idle cores", out)
    assert m and 0 < float(m.group(1)) < 60, out
    assert re.search(r"estimated total: .* on this machine \(\d+ CPUs\)", out), out
