"""Result files: written whole or not at all (`wbc_push.output.atomic_file`), the trial log among them."""

from __future__ import annotations

import numpy as np
import pytest

from wbc_push.output import atomic_file, atomic_write_text
from wbc_push.sim.trial import TrialSpec, run_trial


def test_an_atomic_write_interrupted_leaves_the_old_file_and_no_temporary_one(tmp_path):
    path = tmp_path / "report.md"
    atomic_write_text(path, "old\n")
    with pytest.raises(KeyboardInterrupt), atomic_file(path) as f:
        f.write("half of the new")
        raise KeyboardInterrupt        # killed while writing
    assert path.read_text() == "old\n" and [p.name for p in tmp_path.iterdir()] == ["report.md"]
    atomic_write_text(path, "new\n")
    assert path.read_text() == "new\n" and [p.name for p in tmp_path.iterdir()] == ["report.md"]
    assert oct(path.stat().st_mode & 0o777) == oct(0o666 & ~_umask())


def _umask() -> int:
    import os

    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_the_trial_log_is_written_atomically_and_named_as_numpy_names_it(tmp_path):
    result = run_trial(TrialSpec(duration=0.05), keep_log=True)
    written = result.save_log(tmp_path / "trial")
    assert written == tmp_path / "trial.npz" and [p.name for p in tmp_path.iterdir()] == ["trial.npz"]
    with np.load(written) as data:
        assert len(data["t"]) == 25
    assert result.save_log(tmp_path / "trial.npz") == written         # replaced whole
