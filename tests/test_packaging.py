"""The package as a user installs it: what the wheel holds and requires, the core install without the
extras, and (slow) a fresh non-editable install running the simulator's command line."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import venv
import zipfile
from pathlib import Path

import pytest

from wbc_push.config import shipped_names
from wbc_push.extras import MissingExtraError, missing_extra

REPO = Path(__file__).resolve().parent.parent
EXTRA_MODULES = ("matplotlib", "imageio", "placo", "distributed", "cyclonedds", "optuna")

# Run first in a child interpreter: every import of an extra's module fails as it does where the extra is
# not installed.
BLOCK_EXTRAS = f"""
import importlib.abc, sys
class _NoExtras(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in {EXTRA_MODULES!r}:
            raise ModuleNotFoundError(f"No module named {{name!r}}", name=name)
        return None
sys.meta_path.insert(0, _NoExtras())
"""


def _python_without_extras(code: str, tmp_path: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.run([sys.executable, "-c", BLOCK_EXTRAS + code], capture_output=True, text=True, env=env,
                          cwd=tmp_path, timeout=300)


def _source_copy(tmp_path: Path) -> Path:
    """The files a build reads, copied out of the work tree (a build writes build/ and *.egg-info beside them)."""
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(REPO / name, src / name)
    shutil.copytree(REPO / "wbc_push", src / "wbc_push", ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
    return src


def _clean_env() -> dict[str, str]:
    """The environment of a shell outside this checkout and its virtual environment."""
    return {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}


def test_the_core_modules_import_without_the_extras(tmp_path):
    code = ("import wbc_push.cli, wbc_push.controller, wbc_push.envelope, wbc_push.sim.trial, wbc_push.robot, "
            "wbc_push.taskfile, wbc_push.estimation, wbc_push.capturability\n"
            f"assert not {{m for m in sys.modules if m.split('.')[0] in {EXTRA_MODULES!r}}}\n"
            "print('ok')")
    result = _python_without_extras(code, tmp_path)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "ok"


def test_commands_that_need_the_plots_extra_say_so_in_one_line(tmp_path):
    code = """
import contextlib, io, json
from wbc_push.cli import main
out = {}
for argv in (["demo", "--out", "o"], ["reproduce", "--out", "o"], ["envelope", "--out", "o"]):
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = main(argv)
    out[argv[0]] = [code, err.getvalue()]
print(json.dumps(out))
"""
    result = _python_without_extras(code, tmp_path)
    assert result.returncode == 0, result.stderr
    for command, (code, err) in json.loads(result.stdout).items():
        assert code == 2, (command, err)
        assert err.count("\n") == 1 and err.startswith(f"wbc-push {command}: "), (command, err)
        assert "pip install 'wbc_push[plots]'" in err, (command, err)
    assert not (tmp_path / "o").exists()         # nothing ran before the error


def test_the_dds_transport_without_cyclonedds_says_which_extra(tmp_path):
    code = ("from wbc_push.cli import main\n"
            "raise SystemExit(main(['run', '--transport', 'dds', '--duration', '1']))\n")
    result = _python_without_extras(code, tmp_path)
    assert result.returncode == 2, result.stderr
    assert "pip install 'wbc_push[dds]'" in result.stderr and "Traceback" not in result.stderr


def test_tune_without_optuna_says_which_extra_before_anything_runs(tmp_path):
    (tmp_path / "space.toml").write_text('[batch]\ndv_mps = [0.2]\n[params]\n'
                                         '"wbc.com.weight" = { low = 10.0, high = 1000.0 }\n')
    code = ("from wbc_push.cli import main\n"
            "raise SystemExit(main(['tune', '--space', 'space.toml', '--out', 'o']))\n")
    result = _python_without_extras(code, tmp_path)
    assert result.returncode == 2, result.stderr
    assert result.stderr.count("\n") == 1 and "pip install 'wbc_push[tune]'" in result.stderr, result.stderr
    assert not (tmp_path / "o").exists()


def test_the_tick_benchmark_without_placo_says_which_extra(tmp_path):
    code = ("import runpy; sys.argv = ['tick.py']\n"
            f"runpy.run_path({str(REPO / 'benchmarks' / 'tick.py')!r}, run_name='__main__')")
    result = _python_without_extras(code, tmp_path)
    assert result.returncode == 1
    assert result.stderr.count("\n") == 1 and "pip install 'wbc_push[bench]'" in result.stderr, result.stderr


def test_missing_extra_names_the_extra_only_for_an_extra_module():
    error = missing_extra(ModuleNotFoundError("No module named 'distributed'", name="distributed"), "--executor dask")
    assert isinstance(error, MissingExtraError) and isinstance(error, ImportError)
    assert str(error) == ("--executor dask needs distributed, which is not installed: "
                          "pip install 'wbc_push[distributed]'")
    other = ModuleNotFoundError("No module named 'kiwisolver'", name="kiwisolver")
    assert missing_extra(other, "figures") is other


def test_the_wheel_ships_the_robot_and_task_files_and_no_extra_in_its_core(tmp_path):
    src = _source_copy(tmp_path)
    dist = tmp_path / "dist"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(dist), str(src)],
                   check=True, capture_output=True, text=True, timeout=300)
    (wheel,) = dist.glob("wbc_push-*.whl")
    with zipfile.ZipFile(wheel) as z:
        names = set(z.namelist())
        metadata = z.read(next(n for n in names if n.endswith(".dist-info/METADATA"))).decode()
    for kind in ("robots", "tasks", "reality"):
        shipped = shipped_names(kind)
        assert shipped, kind
        assert {f"wbc_push/{kind}/{name}.toml" for name in shipped} <= names
    assert "wbc_push/tasks/default.toml" in names and "wbc_push/robots/g1.toml" in names
    assert "wbc_push/tasks/spaces/default.toml" in names          # wbc-push tune's search space
    requires = [line.split(":", 1)[1].strip() for line in metadata.splitlines() if line.startswith("Requires-Dist:")]
    core = [r for r in requires if "extra ==" not in r]
    assert any(r.startswith("mujoco") for r in core) and any(r.startswith("pin") for r in core)
    assert not [r for r in core if r.split("=")[0].split(">")[0].split("<")[0].strip() in EXTRA_MODULES]
    extras = {line.split(":", 1)[1].strip() for line in metadata.splitlines() if line.startswith("Provides-Extra:")}
    assert {"plots", "bench", "distributed", "dds", "tune", "dev"} <= extras


@pytest.mark.slow
def test_a_fresh_install_runs_the_standing_trial_from_anywhere(tmp_path):
    """`pip install <checkout>` (not editable, with its dependencies) into a new virtual environment, then
    `wbc-push stand` from another folder: the shipped robot and task files are found in the install."""
    src = _source_copy(tmp_path)
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=True).create(env_dir)
    python, command = env_dir / "bin" / "python", env_dir / "bin" / "wbc-push"
    env = _clean_env()
    install = subprocess.run([str(python), "-m", "pip", "install", "-q", str(src)], capture_output=True, text=True,
                             env=env, cwd=tmp_path, timeout=1800)
    assert install.returncode == 0, install.stderr[-3000:]
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    stand = subprocess.run([str(command), "stand", "--robot", "g1", "--duration", "5", "--json"],
                           capture_output=True, text=True, env=env, cwd=elsewhere, timeout=600)
    assert stand.returncode == 0, stand.stderr[-3000:]
    out = json.loads(stand.stdout)
    assert out["fell"] is False and out["ticks"] == 2500 and out["qp_failures"] == 0
    # the core install has no plots extra: the demo says what to install, in one line
    demo = subprocess.run([str(command), "demo", "--out", "o"], capture_output=True, text=True, env=env,
                          cwd=elsewhere, timeout=300)
    assert demo.returncode == 2 and demo.stderr.count("\n") == 1, demo.stderr[-3000:]
    assert "pip install 'wbc_push[plots]'" in demo.stderr
    # the package in use is the installed one, not this checkout
    where = subprocess.run([str(python), "-c", "import wbc_push; print(wbc_push.__file__)"], capture_output=True,
                           text=True, env=env, cwd=elsewhere, timeout=60)
    assert Path(where.stdout.strip()).is_relative_to(env_dir)
