"""The Python API (``docs/api.md``): ``import rangebench`` changes no process state, the
root exports the API lazily, and the README's "Python API" snippet runs as written."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

_IMPORT_CHECK = """
import os, sys
before_env, before_mods = dict(os.environ), set(sys.modules)
import rangebench
import rangebench.commands.cli  # the CLI module too: its entry point, not its import, configures
after = set(sys.modules) - before_mods
assert dict(os.environ) == before_env, sorted(set(os.environ.items()) ^ set(before_env.items()))
assert 'triton' not in sys.modules, 'triton in sys.modules'
heavy = sorted(m for m in ('torch', 'ultralytics', 'pyrender', 'OpenGL', 'rerun', 'openvino', 'cv2') if m in sys.modules)
assert not heavy, heavy
print(sorted(m for m in after if m.startswith('rangebench')))
"""


def _python(code: str, env: dict | None = None, cwd=None, timeout=120) -> subprocess.CompletedProcess:
    e = {k: v for k, v in os.environ.items() if k not in ("YOLO_OFFLINE", "YOLO_VERBOSE", "YOLO_CONFIG_DIR",
                                                          "PYOPENGL_PLATFORM", "HF_HUB_OFFLINE", "RUST_LOG")}
    e.update(env or {})
    e["PYTHONPATH"] = str(ROOT)
    return subprocess.run([sys.executable, "-c", code], env=e, cwd=cwd or ROOT, capture_output=True, text=True,
                          timeout=timeout)


def test_import_changes_no_process_state():
    """A fresh interpreter: os.environ equal before and after, no triton entry (not even
    a None blocking it), no heavy library loaded."""
    r = _python(_IMPORT_CHECK)
    assert r.returncode == 0, r.stderr
    assert "'rangebench.commands.cli'" in r.stdout and "'rangebench.api'" not in r.stdout


def test_the_check_sees_a_changed_environment():
    """The same check fails on a planted import-time change."""
    planted = _IMPORT_CHECK.replace("import rangebench\n", "import rangebench\nos.environ['YOLO_OFFLINE'] = '1'\n", 1)
    r = _python(planted)
    assert r.returncode != 0 and "YOLO_OFFLINE" in r.stderr


def test_root_exports_the_api_lazily():
    r = _python("import sys, rangebench\n"
                "assert 'rangebench.api' not in sys.modules\n"
                "from rangebench import place_run, eval_run, open_run, PlaceConfig, EvalOptions, EvalReport\n"
                "import rangebench.api as api, rangebench.place.config as pc, rangebench.evaluate.pipeline as pl\n"
                "assert place_run is api.place_run and eval_run is api.eval_run and open_run is api.open_run\n"
                "assert PlaceConfig is pc.PlaceConfig and EvalOptions is pl.EvalOptions\n"
                "import os; assert 'YOLO_OFFLINE' not in os.environ\n"
                "try:\n    rangebench.nothing\nexcept AttributeError as e:\n    print('AE', e)\n")
    assert r.returncode == 0, r.stderr
    assert "has no attribute 'nothing'" in r.stdout


def test_configure_sets_only_what_the_user_did_not():
    r = _python("import os\nfrom rangebench.env import configure\nconfigure()\n"
                "print(os.environ['YOLO_OFFLINE'], os.environ['PYOPENGL_PLATFORM'], os.environ['HF_HUB_OFFLINE'])",
                env={"PYOPENGL_PLATFORM": "osmesa"})
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["1", "osmesa", "1"]


def readme_snippet() -> str:
    """The first ```python block of the README's "## Python API" section."""
    text = (ROOT / "README.md").read_text()
    section = text.split("\n## Python API\n", 1)[1].split("\n## ", 1)[0]
    m = re.search(r"```python\n(.*?)```", section, re.S)
    assert m, "README's Python API section has no python block"
    return m.group(1)


@pytest.mark.slow
def test_readme_snippet_runs(tmp_path):
    """The snippet as written, in a fresh interpreter, from an empty folder (its scene's
    footage rendered under tmp): the numbers it prints are the run's own files'."""
    r = _python(readme_snippet(), env={"RANGEBENCH_FOOTAGE": str(tmp_path / "footage")}, cwd=tmp_path, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    run = tmp_path / "runs" / "api_demo"
    gt = json.loads((run / "ground_truth.json").read_text())
    metrics = json.loads((run / "metrics.json").read_text())
    lines = r.stdout.splitlines()
    assert lines[0] == f"6 frames, {len(gt['annotations'])} annotations in runs/api_demo"
    assert len(gt["annotations"]) == 18 and metrics["n_characters"] == 3
    rate = metrics["summary"]["series"]["avatar"]["detection_rate"]
    assert lines[1].startswith(f"avatar 3 characters, detection rate {rate} D50") and rate > 0.5
    assert lines[2] == "True 3 placements"
    assert all(10 <= row["distance_m"] < 30 for row in metrics["rows"])
