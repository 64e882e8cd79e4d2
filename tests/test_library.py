"""The package as a library: the README's Python API example runs, and the controller side never imports the
simulator."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

README = Path(__file__).resolve().parent.parent / "README.md"


def test_the_readme_api_example_runs(tmp_path):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    assert len(blocks) == 1, "the README has one Python example"
    check = ("\nassert not command.safe_fallback and controller.stats.ticks == 500\n"
             "assert sim.pelvis_position()[2] > 0.6, 'the robot fell'\nprint('ok')\n")
    script = tmp_path / "example.py"
    script.write_text(blocks[0] + check)
    done = subprocess.run([sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip().endswith("ok")


def test_the_controller_side_imports_no_simulator():
    code = ("import sys\nimport wbc_push, wbc_push.controller, wbc_push.locomotion, wbc_push.variants\n"
            "import wbc_push.bridge.runner, wbc_push.bridge.inprocess, wbc_push.bridge.udp, wbc_push.bridge.dds\n"
            "loaded = [m for m in sys.modules if m.split('.')[0] == 'mujoco' or m.startswith('wbc_push.sim')]\n"
            "print(loaded)\nsys.exit(1 if loaded else 0)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, f"the controller side loaded {done.stdout.strip()} {done.stderr[-500:]}"
